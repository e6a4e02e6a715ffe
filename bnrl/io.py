"""Small file helpers shared by the CLI, the report and the trainers: atomic writes, checked checkpoint reads."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

from bnrl.errors import CheckpointError, FileFormatError


def atomic_write_text(path: str | os.PathLike, text: str, encoding: str = "utf-8") -> Path:
    """Write ``text`` to ``path`` so that readers see the old file or the new one, never half of one."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w", encoding=encoding) as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def atomic_write_frame(frame, path: str | os.PathLike, **kwargs) -> Path:
    """Write a pandas frame to ``.csv`` or ``.parquet`` (chosen by extension) atomically."""
    path = Path(path)
    suffix = "".join(path.suffixes[-2:]) if path.name.endswith(".csv.gz") else path.suffix
    if suffix not in (".csv", ".csv.gz", ".parquet"):
        raise FileFormatError(f"cannot write {path.name}: use a .csv, .csv.gz or .parquet file name")
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=suffix)
    os.close(fd)
    try:
        if suffix == ".parquet":
            frame.to_parquet(tmp, **kwargs)
        else:
            frame.to_csv(tmp, **kwargs)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def atomic_torch_save(obj, path: str | os.PathLike) -> Path:
    """``torch.save`` atomically: a temporary file in the same folder, then ``os.replace``."""
    import torch

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    os.close(fd)
    try:
        torch.save(obj, tmp)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def load_torch_checkpoint(path: str | os.PathLike, *, weights_only: bool = True, what: str = "checkpoint"):
    """``torch.load`` a checkpoint, turning a truncated or corrupt file into one :class:`CheckpointError`.

    The message names the file and the fix, and the file is left as it is: resuming over a damaged checkpoint
    must never silently start afresh and overwrite it.
    """
    import pickle
    import zipfile

    import torch

    path = Path(path)
    try:
        return torch.load(path, map_location="cpu", weights_only=weights_only)
    except (RuntimeError, EOFError, OSError, ValueError, KeyError, pickle.UnpicklingError, zipfile.BadZipFile,
            AttributeError, TypeError) as err:
        raise CheckpointError(
            f"{what} {path} cannot be read: it is truncated, corrupt or not a torch file ({type(err).__name__}). "
            "It was left untouched: move or delete it to start afresh, or write to another path"
        ) from None
