"""The model folder on disk: saving and *safe* loading of surrogate members.

Model folders are shared between people, so loading one must never run code from it.

Format 2 (written by :meth:`surrogate.Surrogate.save`)::

    FOLDER/surrogate.json    inputs, targets, metadata, and per member its weights file and
                             hyperparameters (plain JSON)
    FOLDER/member_K.npz      the member's state dict: one array per tensor (NumPy .npz,
                             read with ``allow_pickle=False``: arrays only, no objects)
    FOLDER/spacing_geometry.npz  (optional) the slider's surface points for d* from the
                             attitude (:mod:`surrogate.geometry`; arrays, read the same way)

Format 1 (earlier versions: ``member_K.ckpt``, a torch file) and the Lightning checkpoints
that training writes are read with ``torch.load(weights_only=True)``, PyTorch's restricted
unpickler, which accepts tensors and plain containers only.  Either way the network is
built from the hyperparameters as a :class:`~surrogate.networks.MemberNet` (plain PyTorch:
loading a model does not import Lightning) and the weights are loaded into it with every
name and shape checked.

A member file must be a plain file name inside the folder (no directory part, no link
that leads out of it).  A refused or damaged file raises :class:`ModelFileError` naming it.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import torch

from surrogate.networks import HPARAM_DEFAULTS, MemberBase, MemberNet

FORMAT_VERSION = 2
METADATA_FILE = "surrogate.json"
WEIGHTS_SUFFIX = ".npz"
_TORCH_SUFFIXES = (".ckpt", ".pt", ".pth")


class ModelFileError(ValueError):
    """A model file that is refused (it is outside its folder, or holds something other
    than weights and plain data) or cannot be read."""


# -- writing -------------------------------------------------------------------------------
def _save_npz(path, arrays: dict) -> None:
    """Arrays as ``path`` (.npz, no objects, written atomically)."""
    from physics.files import atomic_target

    with atomic_target(path) as tmp, open(tmp, "wb") as f:
        np.savez(f, **arrays)


def save_member(member: MemberBase, path) -> None:
    """The member's state dict as ``path`` (.npz, written atomically)."""
    _save_npz(path, {k: v.detach().cpu().numpy() for k, v in member.state_dict().items()})


def save_geometry(geometry, path) -> None:
    """A :class:`~surrogate.geometry.SpacingGeometry`'s arrays as ``path`` (.npz, atomic)."""
    _save_npz(path, geometry.arrays())


def load_geometry(folder, record):
    """The :class:`~surrogate.geometry.SpacingGeometry` a model folder's metadata names
    (``record``: {"file": name, "scale_parameter": ..., "info": ...}), its file checked and
    read like a member's (arrays only)."""
    from surrogate.geometry import SpacingGeometry

    folder = Path(folder)
    if not isinstance(record, dict) or not isinstance(record.get("file"), str):
        raise ModelFileError(f"{folder / METADATA_FILE}: 'spacing_geometry' must be {{'file': ..., ...}}, "
                             f"got {record!r:.200}")
    path = member_path(folder, record["file"], "spacing geometry file")
    arrays = {k: v.numpy() for k, v in _read_npz(path).items()}
    try:
        return SpacingGeometry.from_arrays(arrays, record)
    except ValueError as exc:
        raise ModelFileError(f"{path}: {exc}") from None


def member_record(member: MemberBase, weights: str) -> dict:
    """The member's entry in ``surrogate.json``: its weights file and hyperparameters."""
    return {"weights": weights, "hyper_parameters": _plain(dict(member.hparams), "hyper_parameters")}


# -- reading -------------------------------------------------------------------------------
def read_metadata(folder) -> dict:
    """``folder/surrogate.json`` as a dict (a clear error if missing or not JSON)."""
    folder = Path(folder)
    meta_file = folder / METADATA_FILE
    if not meta_file.is_file():
        raise FileNotFoundError(f"{folder}: no {METADATA_FILE}; is this a folder written by Surrogate.save?")
    try:
        meta = json.loads(meta_file.read_text(encoding="utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ModelFileError(f"{meta_file}: not a JSON file ({exc})") from None
    if not isinstance(meta, dict):
        raise ModelFileError(f"{meta_file}: expected a JSON object, got {type(meta).__name__}")
    return meta


def load_members(folder) -> tuple[list[MemberNet], dict]:
    """(members, metadata) of a model folder (format 1 or 2), loaded without running code
    from any of its files."""
    folder = Path(folder)
    meta = read_metadata(folder)
    meta_file = folder / METADATA_FILE
    records = meta.get("members")
    if not isinstance(records, list) or not records:
        raise ModelFileError(f"{meta_file}: 'members' must be a non-empty list, got {records!r}")
    members = []
    for i, rec in enumerate(records):
        if isinstance(rec, str):  # format 1: a checkpoint file name
            members.append(load_checkpoint(member_path(folder, rec)))
        elif isinstance(rec, dict) and set(rec) == {"weights", "hyper_parameters"}:
            path = member_path(folder, rec["weights"])
            members.append(_build(rec["hyper_parameters"], _read_npz(path), path))
        else:
            raise ModelFileError(f"{meta_file}: members[{i}] must be a weights file name or "
                                 f"{{'weights': ..., 'hyper_parameters': ...}}, got {rec!r}")
    return members, meta


def member_path(folder, name, what: str = "member file") -> Path:
    """``folder/name`` for a file named in the folder's metadata (a member's weights, the
    spacing geometry): a plain file name (no directory part, absolute path or '..'), an
    existing file whose real location (links followed) is inside the folder."""
    folder = Path(folder)
    if not isinstance(name, str) or not name or name in (".", "..") or Path(name).name != name or "\\" in name:
        raise ModelFileError(f"{folder / METADATA_FILE}: {what} {name!r} refused: it must be a plain "
                             "file name inside the model folder")
    path = folder / name
    if not path.is_file():
        raise ModelFileError(f"{path}: {what} missing")
    if not path.resolve().is_relative_to(folder.resolve()):
        raise ModelFileError(f"{path}: {what} refused: it leads outside the model folder "
                             f"(to {path.resolve()})")
    return path


def load_checkpoint(path) -> MemberNet:
    """A member from a torch checkpoint (a Lightning ``.ckpt`` or format 1's files) read with
    ``torch.load(weights_only=True)``: tensors and plain data only, never objects."""
    path = Path(path)
    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # the restricted unpickler's refusals and damaged files alike
        raise ModelFileError(f"{path}: refused or unreadable as a weights-only checkpoint "
                             f"({type(exc).__name__}: {_first_line(exc)})") from None
    if not isinstance(ckpt, dict) or not isinstance(ckpt.get("state_dict"), dict):
        raise ModelFileError(f"{path}: not a checkpoint (no state_dict)")
    hp = ckpt.get("hyper_parameters", {})
    return _build(hp, ckpt["state_dict"], path)


def _read_npz(path: Path) -> dict:
    try:
        with np.load(path, allow_pickle=False) as z:
            return {k: torch.from_numpy(np.array(z[k])) for k in z.files}
    except Exception as exc:  # pickled data refused, not a zip, damaged members
        raise ModelFileError(f"{path}: refused or unreadable as a weights file "
                             f"({type(exc).__name__}: {_first_line(exc)})") from None


_INIT_ARGS = set(HPARAM_DEFAULTS)


def _build(hparams, state: dict, path: Path) -> MemberNet:
    """A member built from its hyperparameters, with ``state`` loaded (names and shapes checked)."""
    if not isinstance(hparams, dict):
        raise ModelFileError(f"{path}: hyperparameters must be a mapping, got {type(hparams).__name__}")
    hp = {k: v for k, v in hparams.items() if not str(k).startswith("_")}  # LightningCLI's own notes
    unknown = sorted(set(hp) - _INIT_ARGS)
    if unknown:
        raise ModelFileError(f"{path}: unknown hyperparameter(s) {unknown}; known: {sorted(_INIT_ARGS)}")
    bad = [k for k, v in state.items() if not (isinstance(k, str) and isinstance(v, torch.Tensor))]
    if bad:
        raise ModelFileError(f"{path}: the state dict holds non-tensor entries {bad[:5]}")
    try:
        member = MemberNet(**hp)
        ckpt = {"state_dict": dict(state)}
        member.on_load_checkpoint(ckpt)  # fills what older versions did not have
        own = member.state_dict()
        member.load_state_dict({k: v.to(own[k].dtype) if k in own else v for k, v in ckpt["state_dict"].items()})
    except (TypeError, ValueError, KeyError, RuntimeError) as exc:
        raise ModelFileError(f"{path}: does not match its hyperparameters ({_first_line(exc)})") from None
    member.eval()
    return member


def _plain(obj, where: str):
    """JSON-ready copy of hyperparameters (lists for tuples and arrays)."""
    if isinstance(obj, dict):
        return {str(k): _plain(v, f"{where}.{k}") for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_plain(v, where) for v in obj]
    if isinstance(obj, (np.ndarray, torch.Tensor)):
        return _plain(obj.tolist(), where)
    if isinstance(obj, (bool, str)) or obj is None:
        return obj
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        return float(obj)  # NaN (a landmark no training design had) is written as NaN: Python's json reads it
    raise TypeError(f"{where}: cannot save a {type(obj).__name__} as a hyperparameter")


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip()
    return text.splitlines()[0][:300] if text else type(exc).__name__
