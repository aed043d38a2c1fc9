"""The neural surrogate: an MLP over (design, branch, position along the branch), and a
landmark head over the design.

Near lubricant contact the equilibrium is multi-valued in TP (a fold), so TP is not an
input here: each traced branch is a single-valued curve in its position ``branch_frac``
(see :mod:`surrogate.data`), and the *branch network* maps (design parameters, branch
indicator, position) to the state there -- TP itself, d*, fh, pitch, roll -- and a
stability logit.  Inverting TP(s) to find every equilibrium at a given TP is
:mod:`surrogate.predict`'s job.

The *landmark head* maps the (log) design parameters to the stability boundaries, the
onset (TP and d* at the fold of the flying branch, ``branch_frac`` 0.5) and the end (where
the contact branch loses stability, ``branch_frac`` 0.05).  They are smooth functions of
the design, learned from one row per design, much more precisely than the branch network
can place them along a whole curve; the branch curves are pinned to them
(:func:`surrogate.landmarks.pin_curves`; one network, one set of weights per member, one
loss: points + landmarks).  The head is a polynomial least-squares baseline in the log
design (degree up to ``landmark_degree``, quadratic once there are enough designs; fitted
in closed form to the member's training designs when training starts,
:meth:`SurrogateMLP.fit_landmark_baseline`) plus a small MLP that learns its residual: the
onset TP is close to quadratic in the log design, which a few designs pin down far better
than an MLP alone.  Given enough designs, the baseline may instead be a robust (Huber) fit,
with a kink where that predicts better under cross-validation
(:func:`surrogate.landmarks.landmark_baseline`: a landmark set by the higher of two
mirror-image folds is V-shaped where the slider's asymmetry changes sign).

The networks themselves, and their evaluation, are plain PyTorch (:mod:`surrogate.networks`:
:class:`~surrogate.networks.MemberBase`); this module adds the Lightning training.
"""

from __future__ import annotations

import lightning as L
import torch
import torch.nn.functional as F

from surrogate.columns import BRANCH_INPUTS, DEFAULT_TARGETS
from surrogate.networks import ACTIVATIONS, MemberBase, StackedEnsemble, mlp  # noqa: F401  (all but MemberBase: re-exported)


class SurrogateMLP(MemberBase, L.LightningModule):
    """Branch network (normalized inputs -> normalized continuous targets + one stability
    logit) and landmark head (normalized log design parameters -> normalized landmarks).

    Loss = mean squared error of the normalized targets (optionally weighted per target)
    + ``stability_weight`` x binary cross-entropy of the stability logit
    + ``landmark_weight`` x mean squared error of the normalized boundary landmarks
    (:data:`~surrogate.landmarks.LANDMARK_RESIDUAL`) of every design of the split (the
    DataModule's ``landmarks``; a design without a boundary is left out); the sweep-end
    landmarks are their polynomial baseline.
    The DataModule's normalization is kept in ``hparams.normalization`` (and in buffers),
    so a checkpoint alone can un-normalize (:meth:`predict_physical`,
    :meth:`landmarks_physical`)."""

    def __init__(self, inputs=BRANCH_INPUTS, targets=DEFAULT_TARGETS, hidden: int = 64, layers: int = 3,
                 activation: str = "silu", lr: float = 3e-3, weight_decay: float = 1e-6, stability_weight: float = 0.3,
                 target_weights: list[float] | None = None, scheduler: str = "cosine",
                 landmark_hidden: int = 32, landmark_layers: int = 2, landmark_weight: float = 1.0,
                 landmark_degree: int = 2, normalization: dict | None = None):
        super().__init__()
        self.save_hyperparameters()
        self._build(self.hparams)
        self._landmark_data: dict = {}  # the DataModule's landmark table per split (setup)
        self._landmark_base: dict = {}

    def setup(self, stage: str) -> None:
        """Take the DataModule's normalization (always when fitting; otherwise only if the
        model has none, e.g. testing a checkpoint keeps its own) and its landmark table."""
        dm = getattr(self.trainer, "datamodule", None) if self._trainer is not None else None
        if dm is None:
            return
        norm = getattr(dm, "normalization", None)
        if norm is not None and (stage == "fit" or self.hparams.get("normalization") is None):
            self.set_normalization(norm)
            if getattr(dm, "train_landmarks", None) is not None:
                self.fit_landmark_baseline(*dm.train_landmarks)
        self._landmark_data = dict(getattr(dm, "landmarks", None) or {})
        self._landmark_base = {}  # the head's baseline at those, per split (_landmark_loss)

    # -- training -----------------------------------------------------------------------
    def _landmark_loss(self, stage: str):
        data = self._landmark_data.get(stage)
        if data is None or not len(data[0]):
            return None
        d, target = (t.to(self.device) for t in data)
        ok = torch.isfinite(target) & self.landmark_residual  # (the others' MLP outputs stay 0)
        if not ok.any():
            return None
        if stage not in self._landmark_base:  # (the closed-form part is fixed while training: once per split)
            with torch.no_grad():
                self._landmark_base[stage] = self.landmark_baseline(d)
        head = self.landmark_head(d, self._landmark_base[stage])
        err = torch.where(ok, head - torch.nan_to_num(target), torch.zeros_like(target))
        return (err**2).sum() / ok.sum(), err, ok

    def _common_step(self, batch, stage: str) -> torch.Tensor:
        x, y, stable = batch
        out = self(x)
        mse = ((out[:, :-1] - y) ** 2).mean(0)
        reg = (mse * self.target_weights).mean()
        bce = F.binary_cross_entropy_with_logits(out[:, -1], stable)
        loss = reg + self.hparams.stability_weight * bce
        landmark_loss = self._landmark_loss(stage)
        if landmark_loss is not None:
            loss = loss + self.hparams.landmark_weight * landmark_loss[0]
        n = len(x)
        self.log(f"{stage}_loss", loss, batch_size=n, prog_bar=True, on_step=False, on_epoch=True)
        if stage == "train":  # per-step logging is most of the cost of a step this small: the loss only
            return loss
        acc = ((out[:, -1] > 0).float() == stable).float().mean()
        mae = ((out[:, :-1] - y).abs() * self.y_std).mean(0)  # physical units
        logs = {f"{stage}_mse": reg, f"{stage}_bce": bce, f"{stage}_stability_acc": acc}
        for i, name in enumerate(self.targets):
            logs[f"{stage}_mae_{name}"] = mae[i]
        if landmark_loss is not None:
            logs[f"{stage}_landmark_mse"] = landmark_loss[0]
        self.log_dict(logs, batch_size=n, prog_bar=False, on_step=False, on_epoch=True)
        return loss

    def training_step(self, batch, batch_idx):
        return self._common_step(batch, "train")

    def validation_step(self, batch, batch_idx):
        return self._common_step(batch, "val")

    def test_step(self, batch, batch_idx):
        return self._common_step(batch, "test")

    def predict_step(self, batch, batch_idx, dataloader_idx: int = 0):
        """Physical-unit targets and P(stable) of a (x, y, stable) batch (normalized x)."""
        x = batch[0]
        out = self(x)
        return {"targets": out[:, :-1] * self.y_std + self.y_mean, "p_stable": torch.sigmoid(out[:, -1])}

    def configure_optimizers(self):
        opt = torch.optim.AdamW(self.parameters(), lr=self.hparams.lr, weight_decay=self.hparams.weight_decay)
        if self.hparams.scheduler == "none":
            return opt
        if self.hparams.scheduler == "plateau":
            sched = torch.optim.lr_scheduler.ReduceLROnPlateau(opt, factor=0.5, patience=20)
            return {"optimizer": opt, "lr_scheduler": {"scheduler": sched, "monitor": "val_loss"}}
        t_max = max(1, int(self.trainer.max_epochs or 100)) if self.trainer is not None else 100
        sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=t_max, eta_min=self.hparams.lr * 1e-3)
        return {"optimizer": opt, "lr_scheduler": {"scheduler": sched, "interval": "epoch"}}


