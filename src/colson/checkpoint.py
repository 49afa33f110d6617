"""Checkpoints: safetensors tensors plus a JSON sidecar, never pickles.

A checkpoint `NAME.safetensors` holds every tensor of a nested state (module weights, optimiser moments, RNG
states as uint8 tensors) under dotted keys; `NAME.json` beside it holds the format version, the resolved config,
the training counters and the non-tensor leaves of the state, with each tensor leaf replaced by
{"__tensor__": key}. The replay buffer, large and optional, goes to `NAME.replay.npz`. Every file is written to a
temporary name and renamed into place, so a kill never leaves a torn checkpoint; the sidecar is written last
and names the tensor file's size, so a mismatched pair is detected.
"""

from __future__ import annotations

import io
import json
import os
from pathlib import Path

import numpy as np
import torch
from safetensors import SafetensorError
from safetensors.torch import load as st_load
from safetensors.torch import save as st_save

from colson.io import atomic_write_bytes, atomic_write_json

FORMAT_VERSION = 1
TENSOR_KEY = "__tensor__"


class CheckpointError(RuntimeError):
    """A checkpoint that is missing, torn, of another format version, or does not fit the model."""


def split_state(state, prefix: str = "") -> tuple[dict[str, torch.Tensor], object]:
    """Nested dicts/lists with tensor leaves -> (flat tensors by dotted key, JSON tree with placeholders)."""
    tensors: dict[str, torch.Tensor] = {}

    def walk(node, key):
        if isinstance(node, torch.Tensor):
            tensors[key] = node.detach().cpu().contiguous().clone()
            return {TENSOR_KEY: key}
        if isinstance(node, dict):
            return {"__dict__": [[k, walk(v, f"{key}.{k}" if key else str(k))] for k, v in node.items()]}
        if isinstance(node, (list, tuple)):
            return {"__list__": [walk(v, f"{key}.{i}" if key else str(i)) for i, v in enumerate(node)],
                    "tuple": isinstance(node, tuple)}
        if isinstance(node, (np.floating, np.integer)):
            return node.item()
        if node is None or isinstance(node, (bool, int, float, str)):
            return node
        raise TypeError(f"cannot store {type(node).__name__} at {key!r} in a checkpoint")

    return tensors, walk(state, prefix)


def join_state(tree, tensors: dict[str, torch.Tensor]):
    """Inverse of `split_state`."""
    if isinstance(tree, dict):
        if TENSOR_KEY in tree:
            key = tree[TENSOR_KEY]
            if key not in tensors:
                raise CheckpointError(f"tensor {key!r} named in the sidecar is missing from the tensor file")
            return tensors[key]
        if "__dict__" in tree:
            return {k: join_state(v, tensors) for k, v in tree["__dict__"]}
        if "__list__" in tree:
            items = [join_state(v, tensors) for v in tree["__list__"]]
            return tuple(items) if tree.get("tuple") else items
    return tree


def sidecar_path(path: Path) -> Path:
    return Path(path).with_suffix(".json")


def replay_path(path: Path) -> Path:
    return Path(path).with_suffix(".replay.npz")


def save(path: str | os.PathLike, state: dict, meta: dict, replay: dict[str, np.ndarray] | None = None) -> Path:
    """Write a checkpoint atomically.

    Args:
        path: the .safetensors file; the sidecar and replay file go beside it.
        state: nested dict of tensors and plain values (e.g. `QSM.state_dict()` plus loop state).
        meta: JSON-able extras for the sidecar (config, counters).
        replay: optional arrays of the replay buffer.

    Returns:
        The .safetensors path.
    """
    path = Path(path)
    tensors, tree = split_state(state)
    blob = st_save(tensors)
    if replay is not None:
        buf = io.BytesIO()
        np.savez(buf, **replay)
        atomic_write_bytes(replay_path(path), buf.getvalue())
    atomic_write_bytes(path, blob)
    side = {"format_version": FORMAT_VERSION, "tensor_bytes": len(blob), "has_replay": replay is not None,
            **meta, "state": tree}
    atomic_write_json(sidecar_path(path), side)
    return path


def read_meta(path: str | os.PathLike) -> dict:
    """The sidecar of a checkpoint, version-checked."""
    path = Path(path)
    side = sidecar_path(path)
    if not path.is_file():
        raise CheckpointError(f"checkpoint not found: {path}")
    if not side.is_file():
        raise CheckpointError(f"checkpoint sidecar not found: {side} (a .safetensors file needs its .json)")
    try:
        meta = json.loads(side.read_text())
    except json.JSONDecodeError as e:
        raise CheckpointError(f"unreadable checkpoint sidecar {side}: {e}") from e
    version = meta.get("format_version")
    if version != FORMAT_VERSION:
        raise CheckpointError(f"checkpoint {path} has format version {version!r}; this colson reads version "
                              f"{FORMAT_VERSION}")
    return meta


def load(path: str | os.PathLike, with_replay: bool = False):
    """Read a checkpoint.

    Returns:
        (state, meta, replay): the nested state as saved, the sidecar, and the replay arrays (None unless
        `with_replay` and the checkpoint has them).
    """
    path = Path(path)
    meta = read_meta(path)
    blob = path.read_bytes()
    if meta.get("tensor_bytes") not in (None, len(blob)):
        raise CheckpointError(f"checkpoint {path} does not match its sidecar (torn or mixed write): "
                              f"{len(blob)} bytes, sidecar says {meta['tensor_bytes']}")
    try:
        tensors = st_load(blob)
        state = join_state(meta["state"], tensors)
    except (KeyError, TypeError, ValueError, SafetensorError) as exc:
        raise CheckpointError(f"{path} is not a readable colson checkpoint ({exc})") from None
    replay = None
    if with_replay and meta.get("has_replay"):
        rp = replay_path(path)
        if not rp.is_file():
            raise CheckpointError(f"replay buffer file missing: {rp}")
        with np.load(rp) as z:
            replay = {k: z[k] for k in z.files}
    return state, meta, replay


def check_shapes(module: torch.nn.Module, state: dict[str, torch.Tensor], what: str, source) -> None:
    """Raise CheckpointError naming every missing, unexpected or differently shaped tensor."""
    own = module.state_dict()
    problems = []
    for k, v in own.items():
        if k not in state:
            problems.append(f"missing {k}")
        elif tuple(state[k].shape) != tuple(v.shape):
            problems.append(f"{k}: checkpoint {tuple(state[k].shape)}, model {tuple(v.shape)}")
    problems += [f"unexpected {k}" for k in state if k not in own]
    if problems:
        shown = "; ".join(problems[:8]) + (f"; ... ({len(problems)} in all)" if len(problems) > 8 else "")
        raise CheckpointError(f"{what} weights in {source} do not fit the configured network ({shown}). "
                              f"Was it trained with a different config?")


def load_module(module: torch.nn.Module, state: dict[str, torch.Tensor], what: str, source) -> None:
    check_shapes(module, state, what, source)
    module.load_state_dict(state)
