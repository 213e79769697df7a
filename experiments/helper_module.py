"""What a helper module of the experiment scripts does when it is run as a script itself: it
says which scripts use it, and exits (0 for ``--help``, else 2). Imported by those modules'
``if __name__ == "__main__"`` block only, where the repository is not on the path yet."""

from __future__ import annotations

import sys
from pathlib import Path


def refuse_as_script(module_file: str, scripts: tuple[str, ...]) -> None:
    """Prints that ``module_file`` is a helper module of ``scripts``, and exits."""
    users = ", ".join(f"experiments/{name}" for name in scripts)
    print(f"experiments/{Path(module_file).name} is a helper module of {users}, not a script; "
          "run one of those with --help.")
    raise SystemExit(0 if {"-h", "--help"} & set(sys.argv[1:]) else 2)


if __name__ == "__main__":
    refuse_as_script(__file__, ("bench.py", "sweep.py", "paper.py"))
