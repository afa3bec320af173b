"""benchmarks/slim_wheels.py: the wheels carried to the GPU lose only the members no
training call imports, their RECORD rows with them, and keep every other byte."""

from __future__ import annotations

import pathlib
import subprocess
import sys
import zipfile

import pytest

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent.parent / "benchmarks"))
import slim_wheels  # noqa: E402

KEPT = {
    "mujoco/__init__.py": b"from mujoco._structs import *\n",
    "mujoco/libmujoco.so.3.17.0": bytes(range(256)) * 40,
    "mujoco/mjx/_src/io.py": b"def put_model(m): ...\n",
}
DROPPED = {
    "mujoco/experimental/studio/web/app.js": b"x" * 5000,
    "mujoco/mjx/test_data/humanoid.xml": b"<mujoco/>" * 500,
}


def _wheel(path: pathlib.Path) -> pathlib.Path:
    files = {**KEPT, **DROPPED}
    record = "".join(f"{name},sha256=abc,{len(data)}\n" for name, data in files.items())
    record += "mujoco-3.17.0.dist-info/RECORD,,\n"
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as z:
        for name, data in files.items():
            z.writestr(name, data)
        z.writestr("mujoco-3.17.0.dist-info/RECORD", record)
    return path


def test_a_slimmed_wheel_keeps_all_but_the_dropped_members(tmp_path: pathlib.Path) -> None:
    w = _wheel(tmp_path / "mujoco-3.17.0-cp312-cp312-linux_x86_64.whl")
    before = w.stat().st_size
    saved = slim_wheels.slim_wheel(w)
    assert saved == before - w.stat().st_size > 0
    with zipfile.ZipFile(w) as z:
        assert z.testzip() is None
        names = set(z.namelist())
        assert names == set(KEPT) | {"mujoco-3.17.0.dist-info/RECORD"}
        for name, data in KEPT.items():
            assert z.read(name) == data
        rows = [r.split(",")[0] for r in z.read("mujoco-3.17.0.dist-info/RECORD").decode().split()]
    assert sorted(rows) == sorted([*KEPT, "mujoco-3.17.0.dist-info/RECORD"])
    # Again: nothing left to drop, the file is not rewritten.
    mtime = w.stat().st_mtime_ns
    assert slim_wheels.slim_wheel(w) == 0
    assert w.stat().st_mtime_ns == mtime
    assert not list(tmp_path.glob("*.tmp"))


def test_slim_wheels_refuses_a_folder_without_wheels(tmp_path: pathlib.Path, capsys) -> None:
    with pytest.raises(SystemExit) as e:
        slim_wheels.main(["--dir", str(tmp_path)])
    assert e.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert "no wheels in" in err and "fetch-wheels.sh" in err


def test_slim_wheels_refuses_a_wheel_that_is_not_a_zip(tmp_path: pathlib.Path, capsys) -> None:
    (tmp_path / "broken-1.0-py3-none-any.whl").write_bytes(b"not a zip")
    with pytest.raises(SystemExit) as e:
        slim_wheels.main(["--dir", str(tmp_path)])
    assert e.value.code == 2
    assert "is not a wheel" in capsys.readouterr().err


def test_the_headroom_line_says_what_a_call_has_left() -> None:
    line = slim_wheels.headroom_line(33_020_942, 13_073_708)
    assert line.startswith(
        "a device call carries 33.0 MB of the checkout's files + 13.1 MB of wheels")
    assert "20.0 MiB of its 64 MiB left" in line and "over" not in line
    over = slim_wheels.headroom_line(33_020_942, 35_363_896)
    assert "-1.2 MiB" in over and "it will be refused" in over


def test_checkout_bytes_counts_what_a_call_carries(tmp_path: pathlib.Path) -> None:
    assert slim_wheels.checkout_bytes(tmp_path) is None  # not a git checkout
    repo = tmp_path / "repo"
    (repo / "sub").mkdir(parents=True)
    subprocess.run(["git", "init", "-q", str(repo)], check=True)
    (repo / ".gitignore").write_text("ignored/\n")  # 9 bytes, untracked: carried
    (repo / "tracked.txt").write_bytes(b"x" * 100)
    subprocess.run(["git", "-C", str(repo), "add", "tracked.txt"], check=True)
    (repo / "sub" / "new.txt").write_bytes(b"y" * 20)  # untracked, not ignored: carried
    (repo / "ignored").mkdir()
    (repo / "ignored" / "big.bin").write_bytes(b"z" * 5000)  # ignored: not carried
    assert slim_wheels.checkout_bytes(repo / "sub") == 100 + 20 + 9  # from anywhere in it
