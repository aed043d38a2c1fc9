"""The neural surrogate: an MLP over (design, branch, position along the branch).

Near lubricant contact the equilibrium is multi-valued in TP (a fold), so TP is not an
input here: each traced branch is a single-valued curve in its own arclength coordinate,
and the network maps (design parameters, branch indicator, position along the branch) to
the state there -- TP itself, d*, fh, pitch, roll -- and a stability logit.  Inverting
TP(s) to find every equilibrium at a given TP is :mod:`surrogate.predict`'s job.

Branch coordinate.  The dataset stores three branches per design: ``flying`` (TP = 0 through
the fold and back, unstable beyond it), and the solid-contact branch traced from the jump
point in both directions, ``contact_up`` and ``contact_down``.  Both contact halves start
at the same point and both have ``branch_contact = 1``, so the DataModule's per-branch
``arclength_frac`` is *ambiguous* on the contact branch: (design, contact, s = 0.5) is a
state on ``contact_up`` (TP near 40 nm) and one on ``contact_down`` (TP near 20 nm), and
an MLP fed both would average them.  :class:`BranchDataModule` therefore adds the column
``branch_frac``: ``arclength_frac`` on the flying branch, and on the contact branch the
position along the *whole* contact branch (0 at the low-TP end of ``contact_down``, through
the jump point, to 1 at the top of ``contact_up``).  It is the default input of the model.
"""

from __future__ import annotations

import lightning as L
import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from surrogate.data import DEFAULT_TARGETS, EquilibriumDataModule

BRANCH_INPUTS = ("lube_nm", "steepness", "branch_contact", "branch_frac")
BRANCH_COLUMNS = ("branch_contact", "branch_frac")  # inputs that say where on which branch, not the design
BRANCHES = ("flying", "contact")
ACTIVATIONS = {"silu": nn.SiLU, "tanh": nn.Tanh, "gelu": nn.GELU, "relu": nn.ReLU}


# where the landmarks of a branch sit in ``branch_frac``: flying (TP = 0, fold, end of the
# trace); contact (low-TP end of the trace, loss of stability going down, jump point, top)
FLYING_KNOTS = (0.0, 0.5, 1.0)
CONTACT_KNOTS = (0.0, 0.05, 0.5, 1.0)


def _change_arclength(arc, tp, stable, bound_tp=None):
    """Arclength of the first change of stability along a branch (between the two points
    around it, linear in TP when the boundary's TP is known), or None."""
    ch = np.flatnonzero(np.diff(stable.astype(int)))
    if not len(ch):
        return None
    i = ch[0]
    w = 0.5
    if bound_tp is not None and tp[i + 1] != tp[i]:
        w = float(np.clip((bound_tp - tp[i]) / (tp[i + 1] - tp[i]), 0.0, 1.0))
    return arc[i] + w * (arc[i + 1] - arc[i])


def _warp(a, knots_a, knots_s):
    """Piecewise-linear map of arclengths ``a`` through the landmarks (dropping any that
    are not strictly increasing)."""
    ka, ks = [knots_a[0]], [knots_s[0]]
    for x, s in zip(knots_a[1:], knots_s[1:]):
        if x is not None and x > ka[-1]:
            ka.append(x)
            ks.append(s)
    if len(ka) < 2:
        return np.zeros_like(a)
    if ks[-1] != knots_s[-1]:  # the end landmark was dropped: stretch the last one to 1
        ks[-1] = knots_s[-1]
    return np.interp(a, ka, ks)


def add_branch_frac(pts: dict, bounds: dict | None = None) -> dict:
    """Add ``branch_frac`` to dataset columns from :func:`surrogate.data.load_columns`;
    returns ``pts``.

    ``branch_frac`` is a position along the branch in [0, 1], piecewise linear in the
    arclength between landmarks that sit at the same position for every design: on the
    flying branch TP = 0 (0), the loss of stability at the fold (0.5) and the end of the
    trace (1); on the contact branch (``contact_down`` reversed, then ``contact_up``) its
    low-TP end (0), where it loses stability going down in TP (0.05), the jump point (0.5)
    and its top (1).  Aligning the landmarks makes the curves of different designs alike
    (the fold, where the flying branch turns back and loses stability, is always at 0.5),
    which is what lets a small MLP interpolate between designs.  ``bounds`` (the dataset's
    boundaries) places a change of stability between its two points by its TP; without it,
    half-way."""
    frac = np.zeros(len(pts["tp_nm"]))
    kind, arc, tp, stable = pts["branch_kind"], pts["arclength_nm"], pts["tp_nm"], pts["stable"].astype(bool)

    def bound_tp(bid):
        if bounds is None:
            return None
        r = np.flatnonzero(bounds["branch_id"] == bid)
        return float(bounds["tp_nm"][r[0]]) if len(r) else None

    for d in np.unique(pts["design_id"]):
        of = pts["design_id"] == d
        fly = np.flatnonzero(of & (kind == "flying"))
        if len(fly):
            fly = fly[np.argsort(arc[fly])]
            a = arc[fly]
            fold = _change_arclength(a, tp[fly], stable[fly], bound_tp(pts["branch_id"][fly[0]]))
            frac[fly] = _warp(a, (a[0], fold, a[-1]), FLYING_KNOTS)
        up = np.flatnonzero(of & (kind == "contact_up"))
        down = np.flatnonzero(of & (kind == "contact_down"))
        if not (len(up) or len(down)):
            continue
        down = down[np.argsort(-arc[down])]  # from the low-TP end up to the jump point
        up = up[np.argsort(arc[up])]
        lo = arc[down].max() if len(down) else 0.0
        idx = np.r_[down, up]
        a = np.r_[lo - arc[down], lo + arc[up]]
        bid = pts["branch_id"][down[0]] if len(down) else None
        end = _change_arclength(a, tp[idx], stable[idx], bound_tp(bid) if bid is not None else None)
        frac[idx] = _warp(a, (a[0], end, lo, a[-1]), CONTACT_KNOTS)
    pts["branch_frac"] = frac
    return pts


class BranchDataModule(EquilibriumDataModule):
    """:class:`surrogate.data.EquilibriumDataModule` with the ``branch_frac`` column
    (one coordinate along the whole contact branch) and it as the default input."""

    def __init__(self, path: str = "datasets/femto-small", inputs=BRANCH_INPUTS, targets=DEFAULT_TARGETS,
                 batch_size: int = 256, val_fraction: float = 0.15, test_fraction: float = 0.15, seed: int = 0,
                 num_workers: int = 0, max_designs: int | None = None):
        super().__init__(path, inputs, targets, batch_size, val_fraction, test_fraction, seed, num_workers,
                         max_designs)

    def _load(self):
        pts, bounds, meta = super()._load()
        add_branch_frac(pts, bounds)
        return pts, bounds, meta


def mlp(n_in: int, n_out: int, hidden: int, layers: int, activation: str) -> nn.Sequential:
    act = ACTIVATIONS[activation]
    mods, width = [], n_in
    for _ in range(layers):
        mods += [nn.Linear(width, hidden), act()]
        width = hidden
    mods.append(nn.Linear(width, n_out))
    return nn.Sequential(*mods)


class SurrogateMLP(L.LightningModule):
    """MLP: normalized inputs -> normalized continuous targets + one stability logit.

    Loss = mean squared error of the normalized targets (optionally weighted per target)
    + ``stability_weight`` x binary cross-entropy of the stability logit.  The DataModule's
    normalization is kept in ``hparams.normalization`` (and in buffers), so a checkpoint
    alone can un-normalize (:meth:`predict_physical`)."""

    def __init__(self, inputs=BRANCH_INPUTS, targets=DEFAULT_TARGETS, hidden: int = 64, layers: int = 3,
                 activation: str = "silu", lr: float = 3e-3, weight_decay: float = 1e-6, stability_weight: float = 0.3,
                 target_weights: list[float] | None = None, scheduler: str = "cosine",
                 normalization: dict | None = None):
        super().__init__()
        self.save_hyperparameters()
        if activation not in ACTIVATIONS:
            raise ValueError(f"activation must be one of {sorted(ACTIVATIONS)}, got {activation!r}")
        if scheduler not in ("cosine", "plateau", "none"):
            raise ValueError(f"scheduler must be 'cosine', 'plateau' or 'none', got {scheduler!r}")
        self.inputs, self.targets = tuple(inputs), tuple(targets)
        n_in, n_out = len(self.inputs), len(self.targets)
        self.net = mlp(n_in, n_out + 1, hidden, layers, activation)
        w = torch.ones(n_out) if target_weights is None else torch.tensor(target_weights, dtype=torch.float32)
        self.register_buffer("target_weights", w / w.mean())
        for name, n in (("x_mean", n_in), ("y_mean", n_out)):
            self.register_buffer(name, torch.zeros(n))
        for name, n in (("x_std", n_in), ("y_std", n_out)):
            self.register_buffer(name, torch.ones(n))
        if normalization is not None:
            self.set_normalization(normalization)

    # -- normalization ------------------------------------------------------------------
    def set_normalization(self, nz: dict) -> None:
        if list(nz["inputs"]) != list(self.inputs) or list(nz["targets"]) != list(self.targets):
            raise ValueError(f"normalization is for inputs {nz['inputs']} / targets {nz['targets']}, "
                             f"the model has {list(self.inputs)} / {list(self.targets)}")
        self.hparams["normalization"] = {k: (list(v) if isinstance(v, (list, tuple)) else v) for k, v in nz.items()}
        for k in ("x_mean", "x_std", "y_mean", "y_std"):
            getattr(self, k).copy_(torch.tensor(nz[k], dtype=torch.float32))

    def on_fit_start(self) -> None:
        dm = getattr(self.trainer, "datamodule", None)
        nz = getattr(dm, "normalization", None)
        if nz is not None:
            self.set_normalization(nz)

    def on_test_start(self) -> None:
        if self.hparams.get("normalization") is None:
            self.on_fit_start()

    # -- forward ------------------------------------------------------------------------
    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Normalized inputs (N, n_in) -> (N, n_targets + 1): normalized targets, stability logit."""
        return self.net(x)

    @torch.no_grad()
    def predict_physical(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Physical inputs (N, n_in) -> (physical targets (N, n_targets), P(stable) (N,))."""
        out = self((x - self.x_mean) / self.x_std)
        return out[:, :-1] * self.y_std + self.y_mean, torch.sigmoid(out[:, -1])

    # -- training -----------------------------------------------------------------------
    def _common_step(self, batch, stage: str) -> torch.Tensor:
        x, y, stable = batch
        out = self(x)
        mse = ((out[:, :-1] - y) ** 2).mean(0)
        reg = (mse * self.target_weights).mean()
        bce = F.binary_cross_entropy_with_logits(out[:, -1], stable)
        loss = reg + self.hparams.stability_weight * bce
        n = len(x)
        self.log(f"{stage}_loss", loss, batch_size=n, prog_bar=True, on_step=False, on_epoch=True)
        if stage == "train":  # per-step logging is most of the cost of a step this small: the loss only
            return loss
        acc = ((out[:, -1] > 0).float() == stable).float().mean()
        mae = ((out[:, :-1] - y).abs() * self.y_std).mean(0)  # physical units
        logs = {f"{stage}_mse": reg, f"{stage}_bce": bce, f"{stage}_stability_acc": acc}
        for i, name in enumerate(self.targets):
            logs[f"{stage}_mae_{name}"] = mae[i]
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


class StackedEnsemble(nn.Module):
    """K MLP members with the same architecture evaluated together: their layers' weights
    are stacked, so one batched matmul per layer runs all members (fast on CPU).

    ``forward`` takes *physical* inputs (N, n_in) (or (K, N, n_in)) and returns physical
    targets (K, N, n_targets) and stability logits (K, N)."""

    def __init__(self, members: list[SurrogateMLP]):
        super().__init__()
        if not members:
            raise ValueError("an ensemble needs at least one member")
        hp = members[0].hparams
        for m in members[1:]:
            if (m.hparams.hidden, m.hparams.layers, m.hparams.activation, m.inputs, m.targets) != (
                    hp.hidden, hp.layers, hp.activation, members[0].inputs, members[0].targets):
                raise ValueError("ensemble members must share architecture, inputs and targets")
        self.act = ACTIVATIONS[hp.activation]()
        lins = [[mod for mod in m.net if isinstance(mod, nn.Linear)] for m in members]
        self.weights = nn.ParameterList(
            [nn.Parameter(torch.stack([ls[i].weight.detach().T for ls in lins]), requires_grad=False)
             for i in range(len(lins[0]))])
        self.biases = nn.ParameterList(
            [nn.Parameter(torch.stack([ls[i].bias.detach()[None, :] for ls in lins]), requires_grad=False)
             for i in range(len(lins[0]))])
        for k in ("x_mean", "x_std", "y_mean", "y_std"):
            self.register_buffer(k, torch.stack([getattr(m, k).detach() for m in members]))  # (K, n)

    @property
    def k(self) -> int:
        return self.weights[0].shape[0]

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        if x.dim() == 2:
            x = x.unsqueeze(0).expand(self.k, -1, -1)
        h = (x - self.x_mean[:, None, :]) / self.x_std[:, None, :]
        last = len(self.weights) - 1
        for i, (w, b) in enumerate(zip(self.weights, self.biases)):
            h = torch.baddbmm(b, h, w)
            if i < last:
                h = self.act(h)
        y = h[..., :-1] * self.y_std[:, None, :] + self.y_mean[:, None, :]
        return y, h[..., -1]
