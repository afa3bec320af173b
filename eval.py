#!/usr/bin/env python
"""Evaluate a trained policy: `python eval.py runs/stairs-...` (see --help)."""

import contextlib
import io
import sys

# mujoco.mjx prints "Failed to import warp" to stdout when its optional Warp backend is absent.
with contextlib.redirect_stdout(io.StringIO()):
    from mjx_biped.evaluation import main

if __name__ == "__main__":
    sys.exit(main())
