"""A damaged checkpoint is one `error:` line naming the file and the fix, and is never overwritten.

`bnrl train`, `bnrl learn --checkpoint` and `bnrl control --checkpoint` each resume from a file; a truncated
file (a run killed mid-write by something other than bnrl) or garbage must not end in a torch traceback.
"""

import subprocess
import sys
from pathlib import Path

import pytest

from bnrl.errors import CheckpointError
from bnrl.io import load_torch_checkpoint

BNRL = [sys.executable, "-m", "bnrl.cli"]


def _run(args, cwd):
    return subprocess.run([*BNRL, *args], cwd=cwd, capture_output=True, text=True, timeout=300)


def _damage(path: Path, how: str) -> bytes:
    if how == "truncated":
        data = path.read_bytes()[: max(1, path.stat().st_size // 2)]
    else:
        data = b"\x00garbage" * 50
    path.write_bytes(data)
    return data


def _assert_one_error_line(proc, path: Path, before: bytes):
    assert proc.returncode == 2, proc.stdout + proc.stderr
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    errors = [ln for ln in lines if ln.startswith("error:")]
    assert len(errors) == 1, proc.stderr
    assert "Traceback" not in proc.stderr
    assert path.name in errors[0] and "move or delete it" in errors[0]
    assert path.read_bytes() == before, "the damaged checkpoint was overwritten"


@pytest.mark.parametrize("how", ["truncated", "garbage"])
def test_train_with_a_damaged_checkpoint(tmp_path, how):
    run = tmp_path / "run"
    first = _run(["train", "--env", "spread", "--algo", "maddpg", "--agents", "2", "--episodes", "1",
                  "--seed", "0", "--out", str(run)], tmp_path)
    assert first.returncode == 0, first.stderr
    ckpt = run / "checkpoint.pt"
    before = _damage(ckpt, how)
    again = _run(["train", "--env", "spread", "--algo", "maddpg", "--agents", "2", "--episodes", "2",
                  "--seed", "0", "--out", str(run)], tmp_path)
    _assert_one_error_line(again, ckpt, before)


@pytest.mark.parametrize("how", ["truncated", "garbage"])
def test_learn_with_a_damaged_checkpoint(tmp_path, how):
    assert _run(["data", "generate", "--out", "x.csv", "--d", "4", "--n", "200", "--seed", "0"],
                tmp_path).returncode == 0
    args = ["learn", "x.csv", "--method", "rlss_p", "--iterations", "10", "--checkpoint", "r.pt",
            "--out", "g.json"]
    first = _run(args, tmp_path)
    assert first.returncode == 0, first.stderr
    before = _damage(tmp_path / "r.pt", how)
    _assert_one_error_line(_run(args, tmp_path), tmp_path / "r.pt", before)


@pytest.mark.parametrize("how", ["truncated", "garbage"])
def test_control_with_a_damaged_checkpoint(tmp_path, how):
    args = ["control", "--fault", "0.2,0.8,0.5", "--episodes", "2", "--checkpoint", "loop.pt"]
    first = _run(args, tmp_path)
    assert first.returncode == 0, first.stderr
    before = _damage(tmp_path / "loop.pt", how)
    args[4] = "4"
    _assert_one_error_line(_run(args, tmp_path), tmp_path / "loop.pt", before)


def test_loader_names_the_file_and_keeps_it(tmp_path):
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"PK\x03\x04 not really a zip")
    with pytest.raises(CheckpointError, match="bad.pt"):
        load_torch_checkpoint(bad)
    assert bad.read_bytes() == b"PK\x03\x04 not really a zip"
