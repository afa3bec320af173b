#!/usr/bin/env python
"""Train one biped policy with Brax PPO: `python train.py --terrain stairs` (see --help)."""

import contextlib
import io
import sys

# mujoco.mjx prints "Failed to import warp" to stdout when its optional Warp backend is absent.
with contextlib.redirect_stdout(io.StringIO()):
    from mjx_biped.training import main

if __name__ == "__main__":
    sys.exit(main())
