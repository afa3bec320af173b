"""Shrink the wheels in .whl/ (from ../shared/device/fetch-wheels.sh) for the trip to the GPU.

A device call carries the checkout's files (tracked, and untracked but not ignored) and
its `carry` paths, 64 MiB in all. With the committed policies (28.6 MB of tracked files on
2026-12-24) and the wheels as fetched (35.4 MB) a call had 3 MiB to spare: too little for
XLA's compile cache (7-15 MB) or a few more committed policies. Most of the wheels' bytes
are parts a training call never imports:

- mujoco/experimental/: MuJoCo Studio, a desktop viewer app with its web assets and
  Dear ImGui bindings (15.8 MB packed in mujoco 3.17.0); `import mujoco` does not load it;
- mujoco/mjx/test_data/: the MJCF and mesh files of MJX's own unit tests (6.5 MB).

This rewrites each wheel without those members, and drops their lines from the wheel's
RECORD, so pip installs it as it did the whole one. Every other member is copied byte for
byte with its original zip metadata. Running it again changes nothing.

    python benchmarks/slim_wheels.py [--dir .whl]

Run it after every fetch-wheels.sh (which writes whole wheels again).
"""

from __future__ import annotations

import argparse
import os
import pathlib
import subprocess
import sys
import tempfile
import zipfile

# Prefixes (inside a wheel) that no import on the device reaches; see the docstring.
DROP = ("mujoco/experimental/", "mujoco/mjx/test_data/")
CALL_LIMIT = 64 * 2**20  # what one device call carries: the checkout's files + carry paths


def _git(where: pathlib.Path, *args: str) -> bytes:
    return subprocess.run(["git", "-C", str(where), *args], check=True,
                          capture_output=True).stdout


def checkout_bytes(where: pathlib.Path) -> int | None:
    """Bytes of the checkout's files that every device call carries, wherever in it `where`
    is: the tracked ones and the untracked ones git does not ignore (a new file not yet
    committed travels too); None outside a git checkout."""
    try:
        root = pathlib.Path(_git(where, "rev-parse", "--show-toplevel").decode().strip())
        out = _git(root, "ls-files", "-z", "--cached", "--others", "--exclude-standard")
    except (OSError, subprocess.CalledProcessError):
        return None
    files = {root / f for f in out.decode().split("\0") if f}  # a set: no file twice
    return sum(f.stat().st_size for f in files if f.is_file())


def headroom_line(checkout: int, wheels: int) -> str:
    """How much of a call's 64 MiB the checkout's files and the wheels leave."""
    left = CALL_LIMIT - checkout - wheels
    return (f"a device call carries {checkout / 1e6:.1f} MB of the checkout's files + "
            f"{wheels / 1e6:.1f} MB of wheels: {left / 2**20:.1f} MiB of its 64 MiB left"
            + ("" if left > 0 else " (over: it will be refused)"))


def _dropped(name: str, drop: tuple[str, ...]) -> bool:
    return name.startswith(drop)


def _record_without(text: str, drop: tuple[str, ...]) -> str:
    """A RECORD (CSV: path,hash,size) without the rows of dropped files."""
    kept = [line for line in text.splitlines(keepends=True)
            if not _dropped(line.split(",", 1)[0], drop)]
    return "".join(kept)


def slim_wheel(path: pathlib.Path, drop: tuple[str, ...] = DROP) -> int:
    """Rewrite one wheel without the members under `drop`; returns the bytes saved (0 if
    it had none). Written to a temporary file beside it, then renamed over it, so an
    interrupted run leaves the old wheel whole."""
    with zipfile.ZipFile(path) as z:
        members = z.infolist()
        if not any(_dropped(m.filename, drop) for m in members):
            return 0
        before = path.stat().st_size
        fd, tmp = tempfile.mkstemp(dir=path.parent, suffix=".whl.tmp")
        os.close(fd)
        try:
            with zipfile.ZipFile(tmp, "w") as out:
                for m in members:
                    if _dropped(m.filename, drop):
                        continue
                    data = z.read(m)
                    if m.filename.endswith(".dist-info/RECORD"):
                        data = _record_without(data.decode(), drop).encode()
                    out.writestr(m, data, compress_type=m.compress_type)
            os.replace(tmp, path)
        except BaseException:
            pathlib.Path(tmp).unlink(missing_ok=True)
            raise
    return before - path.stat().st_size


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--dir", default=".whl", help="folder of wheels (default: .whl)")
    args = p.parse_args(argv)
    folder = pathlib.Path(args.dir)
    wheels = sorted(folder.glob("*.whl")) if folder.is_dir() else []
    if not wheels:
        p.error(f"no wheels in {folder}/: run `bash ../shared/device/fetch-wheels.sh` first")
    for w in wheels:
        try:
            saved = slim_wheel(w)
        except zipfile.BadZipFile:
            p.error(f"{w} is not a wheel (a zip file): fetch it again")
        if saved:
            print(f"{w.name}: {saved / 1e6:.1f} MB smaller")
    total = sum(w.stat().st_size for w in wheels)
    print(f"{len(wheels)} wheels in {folder}/: {total / 1e6:.1f} MB")
    checkout = checkout_bytes(folder.resolve())
    if checkout is not None:
        print(headroom_line(checkout, total))
    return 0


if __name__ == "__main__":
    sys.exit(main())
