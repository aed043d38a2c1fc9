"""Torch side of the datasets: a LightningDataModule over a generated dataset folder.

Splits hold out whole *designs* (every branch of a held-out design is held out), so no
point of a sweep has its neighbours in another split, and the test metrics measure what a
user gets on a new design.  Normalization statistics (mean and standard deviation of each
input and continuous target, from the training split only) are part of the module's
``state_dict``, which Lightning stores in every checkpoint, and are exposed as
``normalization`` for the model to keep with its own hyperparameters.
"""

from __future__ import annotations

from pathlib import Path

import lightning as L
import numpy as np
import torch
from torch.utils.data import DataLoader, TensorDataset

from physics.dataset import read_dataset

# derived columns: 1 on the solid-contact branch, and the position along the branch (0..1)
DERIVED = ("branch_contact", "arclength_frac")
DEFAULT_INPUTS = ("lube_nm", "steepness", "branch_contact", "arclength_frac")
DEFAULT_TARGETS = ("tp_nm", "min_spacing_nm", "fh_transducer_nm", "pitch_urad", "roll_urad")


def load_columns(path, only_converged: bool = True) -> tuple[dict, dict, dict]:
    """Dataset columns with the derived ones added (numpy), boundaries and metadata."""
    pts, bds, meta = read_dataset(path)
    if only_converged:
        keep = pts["converged"].astype(bool)
        pts = {k: v[keep] for k, v in pts.items()}
    pts["branch_contact"] = np.isin(pts["branch_kind"], ("contact_up", "contact_down")).astype(float)
    frac = np.zeros(len(pts["tp_nm"]))
    for bid in np.unique(pts["branch_id"]):
        sel = pts["branch_id"] == bid
        s = pts["arclength_nm"][sel]
        frac[sel] = s / s.max() if s.max() > 0 else 0.0
    pts["arclength_frac"] = frac
    return pts, bds, meta


def split_designs(design_ids, val_fraction: float, test_fraction: float, seed: int) -> dict[str, np.ndarray]:
    """Seeded split of the unique design ids into train / val / test (each non-empty when
    there are at least three designs)."""
    ids = np.unique(design_ids)
    rng = np.random.default_rng(seed)
    ids = ids[rng.permutation(len(ids))]
    n = len(ids)
    n_test = max(1, int(round(test_fraction * n))) if n >= 3 else 0
    n_val = max(1, int(round(val_fraction * n))) if n >= 3 else 0
    return {"test": np.sort(ids[:n_test]), "val": np.sort(ids[n_test:n_test + n_val]),
            "train": np.sort(ids[n_test + n_val:])}


class EquilibriumDataModule(L.LightningDataModule):
    """Batches (x, y, stable) of normalized inputs, normalized targets and the stability
    label (0/1) from a dataset folder written by ``python -m physics dataset``.
    ``max_designs`` keeps only the first designs (quick trials)."""

    def __init__(self, path: str = "datasets/femto-small", inputs=DEFAULT_INPUTS, targets=DEFAULT_TARGETS,
                 batch_size: int = 256, val_fraction: float = 0.15, test_fraction: float = 0.15, seed: int = 0,
                 num_workers: int = 0, max_designs: int | None = None):
        super().__init__()
        self.save_hyperparameters()
        self.path = Path(path)
        self.inputs, self.targets = tuple(inputs), tuple(targets)
        self.normalization: dict | None = None
        self.splits: dict | None = None
        self._data: dict = {}

    def _load(self) -> tuple[dict, dict, dict]:
        """Columns, boundaries and metadata of the dataset (subclasses add columns here)."""
        return load_columns(self.path)

    def setup(self, stage: str | None = None) -> None:
        if self._data:
            return
        pts, bounds, meta = self._load()
        if self.hparams.max_designs:  # a subset of designs, for quick trials
            keep = np.isin(pts["design_id"], np.unique(pts["design_id"])[: self.hparams.max_designs])
            pts = {k: v[keep] for k, v in pts.items()}
        missing = [c for c in self.inputs + self.targets if c not in pts]
        if missing:
            raise ValueError(f"{self.path}: no column(s) {missing}; available: {sorted(pts)}")
        self.meta, self.boundaries = meta, bounds
        hp = self.hparams
        if self.splits is None:
            self.splits = split_designs(pts["design_id"], hp.val_fraction, hp.test_fraction, hp.seed)
        x = np.stack([pts[c] for c in self.inputs], 1).astype(np.float64)
        y = np.stack([pts[c] for c in self.targets], 1).astype(np.float64)
        stable = pts["stable"].astype(np.float64)
        masks = {k: np.isin(pts["design_id"], ids) for k, ids in self.splits.items()}
        if self.normalization is None:
            tr = masks["train"]
            self.normalization = {
                "inputs": list(self.inputs), "targets": list(self.targets),
                "x_mean": x[tr].mean(0).tolist(), "x_std": np.maximum(x[tr].std(0), 1e-12).tolist(),
                "y_mean": y[tr].mean(0).tolist(), "y_std": np.maximum(y[tr].std(0), 1e-12).tolist(),
            }
        nz = self.normalization
        xn = (x - np.array(nz["x_mean"])) / np.array(nz["x_std"])
        yn = (y - np.array(nz["y_mean"])) / np.array(nz["y_std"])
        self.columns = pts
        self.masks = masks
        for k, m in masks.items():
            self._data[k] = TensorDataset(torch.tensor(xn[m], dtype=torch.float32),
                                          torch.tensor(yn[m], dtype=torch.float32),
                                          torch.tensor(stable[m], dtype=torch.float32))

    def _loader(self, split: str, shuffle: bool) -> DataLoader:
        return DataLoader(self._data[split], batch_size=self.hparams.batch_size, shuffle=shuffle,
                          num_workers=self.hparams.num_workers)

    def train_dataloader(self):
        return self._loader("train", True)

    def val_dataloader(self):
        return self._loader("val", False)

    def test_dataloader(self):
        return self._loader("test", False)

    def predict_dataloader(self):
        return self._loader("test", False)

    def state_dict(self) -> dict:
        return {"normalization": self.normalization,
                "splits": None if self.splits is None else {k: v.tolist() for k, v in self.splits.items()}}

    def load_state_dict(self, state: dict) -> None:
        self.normalization = state.get("normalization")
        sp = state.get("splits")
        self.splits = None if sp is None else {k: np.array(v, dtype=np.int64) for k, v in sp.items()}
