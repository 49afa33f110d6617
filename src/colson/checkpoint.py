"""Checkpoints: safetensors tensors plus a JSON sidecar, never pickles.

A checkpoint `NAME.safetensors` holds every tensor of a nested state (module weights, optimiser moments, RNG
states as uint8 tensors) under dotted keys; `NAME.json` beside it holds the format version, the resolved config,
the training counters and the non-tensor leaves of the state, with each tensor leaf replaced by
{"__tensor__": key}. The replay buffer, large and optional, goes to `NAME.replay.npz`.

The three files form a set with one commit point. The sidecar is the set's manifest: it records the sha256 of the
tensor file and of the replay file, and `load` reads only files that match it. `save` first writes the new set
under staged names (`.NAME.safetensors.staged`, `.NAME.replay.npz.staged`, `.NAME.json.staged`; each to a temp
file, fsynced, renamed), the staged sidecar last: that rename is the commit point. It then renames the staged
files over the public ones, the sidecar last. A kill before the commit point leaves the old set untouched and
its staged files are discarded; a kill after it leaves a committed set that `recover` installs (`save` and every
training start call it, which also removes orphan temp files). A reader never sees a mixed set: `load` takes a
committed set that is not installed yet (its files under staged or public names), else the public set, and
raises CheckpointError naming the file where no set is complete. Sidecars without hashes (files written before
the manifest, such as the shipped policies) are checked by the tensor file's size only, as before.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import zipfile
from pathlib import Path

import numpy as np
import torch
from safetensors import SafetensorError
from safetensors.torch import load as st_load
from safetensors.torch import save as st_save

from colson.io import atomic_write_bytes, atomic_write_json, fsync_dir, remove_temp_files

FORMAT_VERSION = 2
"""Version 2 splits the training config's learner fields into `learner` and `params`."""
READABLE_VERSIONS = (1, 2)
"""Versions this colson loads: a version-1 sidecar's config is migrated as it is read (`TrainConfig.migrate`);
the tensor layout is the same."""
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


def staged_path(public: Path) -> Path:
    """Where `save` writes a file of the set before the commit point (hidden, and no checkpoint suffix)."""
    public = Path(public)
    return public.with_name(f".{public.name}.staged")


def _set_files(path: Path) -> dict[str, Path]:
    """The public files of the set, in the order `save` installs them: the sidecar, which names the others, last."""
    return {"replay": replay_path(path), "tensors": path, "sidecar": sidecar_path(path)}


def _sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def _file_sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 24), b""):
            digest.update(chunk)
    return digest.hexdigest()


def save(path: str | os.PathLike, state: dict, meta: dict, replay: dict[str, np.ndarray] | None = None) -> Path:
    """Write a checkpoint set atomically: a kill at any moment leaves either the old set or the new one.

    Args:
        path: the .safetensors file; the sidecar and replay file go beside it.
        state: nested dict of tensors and plain values (e.g. `QSM.state_dict()` plus loop state).
        meta: JSON-able extras for the sidecar (config, counters).
        replay: optional arrays of the replay buffer.

    Returns:
        The .safetensors path.
    """
    path = Path(path)
    recover(path)  # an earlier save killed mid-way: finish it or drop it, so its staged files are not reused
    files = _set_files(path)
    tensors, tree = split_state(state)
    blob = st_save(tensors)
    hashes = {"tensors": _sha256(blob)}
    if replay is not None:
        buf = io.BytesIO()
        np.savez(buf, **replay)
        hashes["replay"] = _sha256(buf.getvalue())
        atomic_write_bytes(staged_path(files["replay"]), buf.getvalue())
    atomic_write_bytes(staged_path(path), blob)
    side = {"format_version": FORMAT_VERSION, "tensor_bytes": len(blob), "sha256": hashes,
            "has_replay": replay is not None, **meta, "state": tree}
    atomic_write_json(staged_path(files["sidecar"]), side)  # the commit point
    _install(path)
    return path


def recover(path: str | os.PathLike) -> None:
    """Finish a `save` of this set that was killed after its commit point, or drop one killed before it, and
    remove the temp files of its writes. Only the process that writes the set (the run folder's lock holder)
    may call it."""
    path = Path(path)
    if staged_path(sidecar_path(path)).is_file():
        _install(path)
    else:
        for public in _set_files(path).values():
            staged_path(public).unlink(missing_ok=True)
    remove_temp_files(path.parent, [n for f in _set_files(path).values() for n in (f.name, staged_path(f).name)])


def _install(path: Path) -> None:
    """Rename a committed staged set over the public files, the sidecar last. Repeating it after a kill part-way
    finishes the job, since each rename either happened or did not."""
    for public in _set_files(path).values():
        staged = staged_path(public)
        if staged.is_file():
            os.replace(staged, public)
    fsync_dir(path.parent)


def _read_sidecar(side: Path, path: Path) -> dict:
    try:
        meta = json.loads(side.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise CheckpointError(f"unreadable checkpoint sidecar {side}: {e}") from None
    if not isinstance(meta, dict):
        raise CheckpointError(f"checkpoint sidecar {side} holds a JSON {type(meta).__name__}, not an object; "
                              f"it is not the sidecar of a colson checkpoint")
    version = meta.get("format_version")
    if version not in READABLE_VERSIONS:
        raise CheckpointError(f"checkpoint {path} has format version {version!r}; this colson reads versions "
                              f"{', '.join(map(str, READABLE_VERSIONS))}")
    return meta


def read_meta(path: str | os.PathLike) -> dict:
    """The sidecar of a checkpoint, version-checked."""
    path = Path(path)
    side = sidecar_path(path)
    if not path.is_file():
        raise CheckpointError(f"checkpoint not found: {path}")
    if not side.is_file():
        raise CheckpointError(f"checkpoint sidecar not found: {side} (a .safetensors file needs its .json)")
    return _read_sidecar(side, path)


def _complete_set(path: Path, with_replay: bool) -> tuple[dict, bytes, Path | None]:
    """(sidecar, tensor bytes, replay file) of the newest complete set: a committed staged one (whose files lie
    under their staged names or, once renamed, the public ones), else the public one."""
    side = sidecar_path(path)
    candidates = [(side, [path], [replay_path(path)])]
    if staged_path(side).is_file():
        candidates.insert(0, (staged_path(side), [staged_path(path), path],
                              [staged_path(replay_path(path)), replay_path(path)]))
    errors = []
    for side_file, tensor_files, replay_files in candidates:
        try:
            meta = read_meta(path) if side_file == side else _read_sidecar(side_file, path)
            blob = _matching_tensors(meta, tensor_files, side_file)
            rp = None
            if with_replay and meta.get("has_replay"):
                rp = _matching_replay(meta, replay_files, side_file)
            return meta, blob, rp
        except (CheckpointError, OSError) as e:  # OSError: a staged file renamed away while being read
            errors.append(e)
    raise errors[-1]  # the public set's


def _recorded_hash(meta: dict, role: str) -> str | None:
    """The sha256 the sidecar records for a file of the set; None for sidecars from before the manifest."""
    hashes = meta.get("sha256")
    return hashes.get(role) if isinstance(hashes, dict) else None


def _matching_tensors(meta: dict, files: list[Path], side: Path) -> bytes:
    """The bytes of the first of `files` whose size and sha256 are those the sidecar records."""
    want_bytes, want_hash = meta.get("tensor_bytes"), _recorded_hash(meta, "tensors")
    present = [f for f in files if f.is_file()]
    if not present:
        raise CheckpointError(f"checkpoint not found: {files[-1]}")
    for f in present:
        blob = f.read_bytes()
        if want_bytes not in (None, len(blob)):
            why = f"{len(blob)} bytes, sidecar says {want_bytes}"
        elif want_hash not in (None, _sha256(blob)):
            why = "its sha256 differs from the one the sidecar records"
        else:
            return blob
    raise CheckpointError(f"checkpoint {f} does not match its sidecar {side} (torn or mixed write): {why}")


def _matching_replay(meta: dict, files: list[Path], side: Path) -> Path:
    want_hash = _recorded_hash(meta, "replay")
    for f in files:
        if f.is_file() and want_hash in (None, _file_sha256(f)):
            return f
    if not any(f.is_file() for f in files):
        raise CheckpointError(f"replay buffer file missing: {files[-1]}")
    raise CheckpointError(f"replay buffer {files[-1]} does not match its sidecar {side} (torn or mixed write): "
                          f"its sha256 differs from the one the sidecar records")


def _read_replay(rp: Path) -> dict[str, np.ndarray]:
    """The arrays of a replay file; a file that is not an .npz archive is refused (never unpickled)."""
    try:
        with np.load(rp, allow_pickle=False) as z:
            return {k: z[k] for k in z.files}
    except (ValueError, OSError, EOFError, AttributeError, TypeError, zipfile.BadZipFile):
        raise CheckpointError(f"replay buffer {rp} is not a NumPy .npz archive of arrays (the NAME.replay.npz "
                              f"that colson writes beside a training checkpoint)") from None


def load(path: str | os.PathLike, with_replay: bool = False):
    """Read a checkpoint: its newest complete set, verified against the sidecar's size and hashes.

    Returns:
        (state, meta, replay): the nested state as saved, the sidecar, and the replay arrays (None unless
        `with_replay` and the checkpoint has them).
    """
    path = Path(path)
    meta, blob, rp = _complete_set(path, with_replay)
    try:
        tensors = st_load(blob)
        state = join_state(meta["state"], tensors)
    except (KeyError, TypeError, ValueError, AttributeError, SafetensorError) as exc:
        raise CheckpointError(f"{path} is not a readable colson checkpoint ({exc})") from None
    if not isinstance(state, dict):
        raise CheckpointError(f"{path} is not a readable colson checkpoint: the sidecar's 'state' is a "
                              f"{type(state).__name__}, not an object of tensors and values")
    replay = _read_replay(rp) if rp is not None else None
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


def check_finite(state: dict[str, torch.Tensor], what: str, source) -> None:
    """Raise CheckpointError naming the first weight tensor that holds NaN or inf (a diverged or damaged run
    whose actions would be NaN)."""
    for k, v in state.items():
        if v.is_floating_point() and not bool(torch.isfinite(v).all()):
            bad = int((~torch.isfinite(v)).sum())
            raise CheckpointError(f"{what} weights in {source} are not finite: tensor {k!r} holds {bad} NaN or "
                                  f"inf value(s) of {v.numel()}")


def load_module(module: torch.nn.Module, state: dict[str, torch.Tensor], what: str, source) -> None:
    """Load checked weights: shapes that fit the module, finite values."""
    check_shapes(module, state, what, source)
    check_finite(state, what, source)
    module.load_state_dict(state)
