"""The trainers' checkpoints: ``out/checkpoint.pt`` as a :class:`bnrl.io.RunCheckpoint` (the settings a
resume may change, format-1 files read on), the RNG states they hold, when to write one, and the read of a
trained run for its policy."""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import numpy as np
import torch

from bnrl.errors import CheckpointError, ConfigError
from bnrl.io import RunCheckpoint, read_checkpoint


def rng_state(rng: np.random.Generator) -> dict[str, Any]:
    """Every RNG state a trainer uses (torch's global generator and ``rng``), checkpoint-ready."""
    return {"torch": torch.get_rng_state(), "numpy": json.dumps(rng.bit_generator.state)}


def set_rng_state(rng: np.random.Generator, state: dict[str, Any]) -> None:
    """Restore what :func:`rng_state` saved."""
    torch.set_rng_state(state["torch"])
    rng.bit_generator.state = json.loads(state["numpy"])


def checkpoint_due(before: int, after: int, every: int, total: int) -> bool:
    """Checkpoint after a round that ended at episode ``after`` (began at ``before``)? At the end, and
    whenever the round passed a multiple of ``every`` (0: only at the end)."""
    return after == total or (every > 0 and after // every > before // every)


RESUMABLE: tuple[str, ...] = ("episodes", "out", "checkpoint_every", "progress", "threads")
"""The trainer settings a resumed run may change; every other one (and the seed) must be the checkpoint's."""


def _legacy(raw: dict) -> dict | None:
    """A trainer checkpoint of format 1 (``meta``, ``config`` and the state side by side) in format 2's terms."""
    meta = raw.get("meta")
    if not isinstance(meta, dict) or not isinstance(raw.get("config"), dict):
        return None
    return {"kind": meta.get("algo"), "config": raw["config"], "data": None,
            "state": {k: v for k, v in raw.items() if k != "config"}}


def run_checkpoint(cfg, algo: str, on_mismatch=None, normalise=None) -> RunCheckpoint:
    """``cfg.out/checkpoint.pt`` as the :class:`~bnrl.io.RunCheckpoint` of a ``algo`` run with config ``cfg``:
    a resume is refused unless every setting outside :data:`RESUMABLE` is the checkpoint's. ``normalise(config)``
    fills in what a format-1 checkpoint's config lacked (a trainer's older defaults)."""
    out = Path(cfg.out)

    def legacy(raw: dict) -> dict | None:
        saved = _legacy(raw)
        if saved is not None and normalise is not None:
            saved["config"] = normalise(saved["config"])
        return saved

    return RunCheckpoint(out / "checkpoint.pt", algo, cfg, resumable=RESUMABLE, defaults=type(cfg)(),
                         legacy=legacy, what="training checkpoint", on_mismatch=on_mismatch,
                         fix=f"pass the same config, or delete {out} (or use a new out folder) to start afresh")


def load_checkpoint(path: str | os.PathLike, algo: str | None = None, env: str | None = None,
                    n_agents: int | None = None) -> dict[str, Any]:
    """A trained run's checkpoint (its state, with ``config`` the settings it was trained with), checked to be
    the one asked for.

    A checkpoint carries ``meta = {"algo", "env", "n_agents", "obs_dim", "n_actions"}``. Passing ``algo``,
    ``env`` or ``n_agents`` that differ from the checkpoint's raises :class:`ConfigError` naming both.
    """
    path = Path(path)
    if path.is_dir():
        path = path / "checkpoint.pt"
    if not path.exists():
        raise ConfigError(f"no checkpoint at {path}: train a run into that folder first")
    saved = read_checkpoint(path, legacy=_legacy, what="training checkpoint")
    state = saved["state"]
    meta = state.get("meta") if isinstance(state, dict) else None
    if not isinstance(meta, dict):
        raise CheckpointError(f"{path} is not a bnrl training checkpoint (no meta); move or delete it")
    for key, want in (("algo", algo), ("env", env), ("n_agents", n_agents)):
        if want is not None and meta[key] != want:
            raise ConfigError(
                f"checkpoint {path} was trained with {key}={meta[key]!r}, but {key}={want!r} was asked for; "
                f"use a new out folder (or {key}={meta[key]!r})"
            )
    return {**state, "config": saved["config"]}
