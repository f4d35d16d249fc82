"""The `ftcollect` console script (and `python -m ftcollect`): the command line, with Ctrl-C
handled from its first import and no OpenGL probing (ftcollect never renders)."""

from __future__ import annotations

import os
import sys


def main() -> None:
    # MuJoCo's classic renderer looks for GLFW at import (a subprocess on some systems);
    # nothing here renders, and a user's own MUJOCO_GL is kept
    os.environ.setdefault("MUJOCO_GL", "disable")
    try:
        from ftcollect.cli import main as cli
    except KeyboardInterrupt:
        sys.stderr.write("\nftcollect interrupted while starting: nothing was done\n")
        raise SystemExit(130) from None
    cli()


if __name__ == "__main__":
    main()
