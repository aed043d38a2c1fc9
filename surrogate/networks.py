"""The surrogate's networks in plain PyTorch (no Lightning): one ensemble member's network
and landmark head (:class:`MemberNet`, with :class:`MemberBase` the part it shares with the
training module :class:`surrogate.model.SurrogateMLP`), and the members evaluated together
(:class:`StackedEnsemble`).

Prediction needs only this module: :meth:`surrogate.Surrogate.load` builds
:class:`MemberNet` members, so a script or the screening CLI that predicts does not import
Lightning (seconds of start-up).  A member's state dict has the same names either way, so a
trained :class:`~surrogate.model.SurrogateMLP` and a loaded :class:`MemberNet` hold the same
weights and buffers.  See :mod:`surrogate.model` for what the two heads learn.
"""

from __future__ import annotations

import math

import numpy as np
import torch
from torch import nn

from surrogate.columns import BRANCH_COORDINATES, BRANCH_INPUTS, DEFAULT_TARGETS
from surrogate.landmarks import (
    FOLD_LAW_MAX_RESIDUAL,
    FOLD_LAW_TERMS,
    LANDMARK_LOG,
    LANDMARK_RESIDUAL,
    LANDMARKS,
    baseline_value,
    design_features,
    fold_law_powers,
    fold_law_spec,
    kink_places,
    landmark_baseline,
    model_landmarks,
    poly_terms,
)

# the landmark baseline's kinks (surrogate.landmarks.landmark_baseline), as buffers of these
# shapes for n_design inputs and n_landmarks: one-hot input axis, place, coefficients
_KINK_SHAPES = {"l_kink_axis": lambda n_d, n_l: (n_d, n_l), "l_kink_at": lambda n_d, n_l: (n_l,),
                "l_kink_w": lambda n_d, n_l: (n_d + 1, n_l)}
# and its kriging fits (surrogate.kriging), for n training designs: their normalized log
# design, the processes' inverse length scales and weights (zero where a landmark has none)
_GP_SHAPES = {"l_gp_z": lambda n, n_d, n_l: (n, n_d), "l_gp_scale": lambda n, n_d, n_l: (n_d, n_l),
              "l_gp_weight": lambda n, n_d, n_l: (n, n_l)}

ACTIVATIONS = {"silu": nn.SiLU, "tanh": nn.Tanh, "gelu": nn.GELU, "relu": nn.ReLU}


def mlp(n_in: int, n_out: int, hidden: int, layers: int, activation: str) -> nn.Sequential:
    act = ACTIVATIONS[activation]
    mods, width = [], n_in
    for _ in range(layers):
        mods += [nn.Linear(width, hidden), act()]
        width = hidden
    mods.append(nn.Linear(width, n_out))
    return nn.Sequential(*mods)


# a member's hyperparameters and their defaults (SurrogateMLP's constructor has the same
# arguments, which LightningCLI reads from its signature; tests/test_model_files.py checks they agree)
HPARAM_DEFAULTS = {"inputs": BRANCH_INPUTS, "targets": DEFAULT_TARGETS, "hidden": 64, "layers": 3,
                   "activation": "silu", "lr": 3e-3, "weight_decay": 1e-6, "stability_weight": 0.3,
                   "target_weights": None, "scheduler": "cosine", "landmark_hidden": 32, "landmark_layers": 2,
                   "landmark_weight": 1.0, "landmark_degree": 2, "normalization": None}


class MemberBase:
    """One member's network (normalized inputs -> normalized continuous targets + one
    stability logit), landmark head (normalized log design parameters -> normalized
    landmarks), normalization buffers and their physical-unit evaluation: the part shared
    by :class:`MemberNet` (prediction) and :class:`~surrogate.model.SurrogateMLP`
    (training).  The subclass's ``hparams`` holds the hyperparameters."""

    def _build(self, hp: dict) -> None:
        """The network, the landmark head and the buffers, from the hyperparameters ``hp``
        (every key of :data:`HPARAM_DEFAULTS`)."""
        activation, scheduler, landmark_degree = hp["activation"], hp["scheduler"], hp["landmark_degree"]
        normalization, target_weights = hp["normalization"], hp["target_weights"]
        if activation not in ACTIVATIONS:
            raise ValueError(f"activation must be one of {sorted(ACTIVATIONS)}, got {activation!r}")
        if scheduler not in ("cosine", "plateau", "none"):
            raise ValueError(f"scheduler must be 'cosine', 'plateau' or 'none', got {scheduler!r}")
        if not (isinstance(landmark_degree, int) and 0 <= landmark_degree <= 4):
            raise ValueError(f"landmark_degree must be an integer in 0..4, got {landmark_degree!r}")
        self.inputs, self.targets = tuple(hp["inputs"]), tuple(hp["targets"])
        self.design_inputs = tuple(c for c in self.inputs if c not in BRANCH_COORDINATES)
        n_in, n_out = len(self.inputs), len(self.targets)
        self.net = mlp(n_in, n_out + 1, hp["hidden"], hp["layers"], activation)
        w = torch.ones(n_out) if target_weights is None else torch.tensor(target_weights, dtype=torch.float32)
        self.register_buffer("target_weights", w / w.mean())
        for name, n in (("x_mean", n_in), ("y_mean", n_out)):
            self.register_buffer(name, torch.zeros(n))
        for name, n in (("x_std", n_in), ("y_std", n_out)):
            self.register_buffer(name, torch.ones(n))
        # the landmarks (a checkpoint of an earlier version may have fewer: its normalization names them)
        self._build_landmark_head((normalization or {}).get("landmarks", model_landmarks()))
        if normalization is not None:
            self.set_normalization(normalization)

    def _build_landmark_head(self, names) -> None:
        """The landmark head for the landmarks ``names`` (its MLP, at the baseline: zero last
        layer) and its buffers, at their identity values until a normalization sets them."""
        hp = self.hparams
        unknown = [c for c in names if c not in LANDMARKS]
        if unknown:
            raise ValueError(f"unknown landmark(s) {unknown}; known: {list(LANDMARKS)}")
        self.landmark_names = tuple(names)
        n_d, n_l = len(self.design_inputs), len(self.landmark_names)
        with torch.random.fork_rng():  # the point network's training does not hinge on the head's size
            self.landmark_net = mlp(n_d, n_l, hp["landmark_hidden"], hp["landmark_layers"], hp["activation"])
        nn.init.zeros_(self.landmark_net[-1].weight)  # the head starts as the polynomial baseline
        nn.init.zeros_(self.landmark_net[-1].bias)
        self.register_buffer("landmark_log", torch.tensor([LANDMARK_LOG[LANDMARKS.index(c)]
                                                           for c in self.landmark_names]))
        self.register_buffer("landmark_residual", torch.tensor([c in LANDMARK_RESIDUAL for c in self.landmark_names]))
        self.register_buffer("l_present", torch.ones(n_l, dtype=torch.bool))  # NaN out the others
        self.register_buffer("fold_power", torch.zeros(n_l), persistent=False)  # (set from the normalization)
        for name, n in (("d_mean", n_d), ("l_mean", n_l)):
            self.register_buffer(name, torch.zeros(n))
        for name, n in (("d_std", n_d), ("l_std", n_l), ("l_res", n_l)):
            self.register_buffer(name, torch.ones(n))
        self.l_poly_degree = 0  # the polynomial baseline of the landmarks (none: a zero constant)
        self.register_buffer("l_poly", torch.zeros(1, n_l))
        for name, shape in _KINK_SHAPES.items():  # its kinks (none: zeros)
            self.register_buffer(name, torch.zeros(*shape(n_d, n_l)))
        for name, shape in _GP_SHAPES.items():  # its kriging fits (none: no designs)
            self.register_buffer(name, torch.zeros(*shape(0, n_d, n_l), dtype=torch.float64))

    @property
    def fold_law(self) -> dict:
        """{"band", "terms"}: the fold law's band below the onset and number of terms, as the
        training data fitted it (:func:`~surrogate.landmarks.fold_law_spec`)."""
        return fold_law_spec(self.landmark_names, (self.hparams.get("normalization") or {}).get("fold_law"))

    # -- normalization ------------------------------------------------------------------
    def set_normalization(self, norm: dict) -> None:
        if list(norm["inputs"]) != list(self.inputs) or list(norm["targets"]) != list(self.targets):
            raise ValueError(f"normalization is for inputs {norm['inputs']} / targets {norm['targets']}, "
                             f"the model has {list(self.inputs)} / {list(self.targets)}")
        if "d_mean" not in norm:  # an identity landmark normalization (hand-made normalizations in tests)
            n_l = len(self.landmark_names)
            norm = {**norm, "design_inputs": list(self.design_inputs), "landmarks": list(self.landmark_names),
                  "d_mean": [0.0] * len(self.design_inputs), "d_std": [1.0] * len(self.design_inputs),
                  "l_mean": [0.0] * n_l, "l_std": [1.0] * n_l}
        if list(norm["landmarks"]) != list(self.landmark_names) and self.hparams.get("normalization") is None:
            self._build_landmark_head(norm["landmarks"])  # a new model takes the data's landmarks
        if list(norm["landmarks"]) != list(self.landmark_names):
            raise ValueError(f"normalization is for landmarks {norm['landmarks']}, the model has "
                             f"{list(self.landmark_names)}")
        self.hparams["normalization"] = {k: (list(v) if isinstance(v, (list, tuple)) else v) for k, v in norm.items()}
        self.fold_power.copy_(torch.as_tensor(fold_law_powers(self.landmark_names, self.fold_law), dtype=torch.float32))
        for k in ("x_mean", "x_std", "y_mean", "y_std", "d_mean", "d_std", "l_mean", "l_std"):
            getattr(self, k).copy_(torch.tensor(norm[k], dtype=torch.float32))
        if "l_present" in norm:
            self.l_present.copy_(torch.tensor(norm["l_present"], dtype=torch.bool))
        if "l_poly" in norm:  # (normalizations from before the baseline have none: the head alone)
            self.l_poly_degree = int(norm["l_poly_degree"])
            self.l_poly = torch.tensor(norm["l_poly"], dtype=torch.float32)
            self.l_res.copy_(torch.tensor(norm["l_res"], dtype=torch.float32))
        for k in _KINK_SHAPES:  # (normalizations from before the kinks have none)
            if k in norm:
                getattr(self, k).copy_(torch.tensor(norm[k], dtype=torch.float32))
        if "l_gp_z" in norm:  # (nor from before the kriging fits; float64: surrogate.kriging.gp_value)
            n = len(norm["l_gp_z"])
            for k, shape in _GP_SHAPES.items():
                setattr(self, k, torch.tensor(norm[k], dtype=torch.float64).reshape(
                    shape(n, len(self.design_inputs), len(self.landmark_names))))

    def on_load_checkpoint(self, checkpoint: dict) -> None:
        # a checkpoint from before the polynomial baseline: none (a zero baseline, unit scale);
        # from before the sweep-end landmarks: every landmark has a learned residual; from
        # before the baseline's kinks: none
        for k in ("l_poly", "l_res", "landmark_residual", "l_present", *_KINK_SHAPES, *_GP_SHAPES):
            checkpoint["state_dict"].setdefault(k, getattr(self, k))

    def fit_landmark_baseline(self, dn, ln) -> None:
        """Fit the landmark head's polynomial baseline (degree ``landmark_degree``,
        :func:`surrogate.landmarks.landmark_baseline`) to the training designs' normalized
        log design ``dn`` (D, n_design) and normalized landmarks ``ln`` (D, n_landmarks), in
        closed form; it is kept in ``hparams.normalization`` (the checkpoint's and the saved
        surrogate's) with the statistics.  A landmark the baseline fits by kriging gets no
        learned residual (its process is the model of the residual).  The fold law's coefficient is kept only where the
        baseline fits it to within :data:`~surrogate.landmarks.FOLD_LAW_MAX_RESIDUAL` of its
        mean (rms, on these designs): otherwise the head gives NaN for it and for the law's
        other coefficients (:data:`~surrogate.landmarks.FOLD_LAW_TERMS`), and the law is not
        applied (a cubic baseline of the one-term c on the six-parameter set: 31 %, where the
        law moved the unstable states just past the fold off)."""
        joint = FOLD_LAW_TERMS[:self.fold_law["terms"]] if self.fold_law["terms"] > 2 else ()
        base = landmark_baseline(np.asarray(dn, np.float64), np.asarray(ln, np.float64),
                                 self.hparams.get("landmark_degree", 2),
                                 plain=[j for j, n in enumerate(self.landmark_names) if n in joint])
        norm = {**self.hparams["normalization"], **base}
        for j, fit in enumerate(base["l_fit"]):  # a process is the residual's model: no MLP on top of it
            if fit.startswith("kriging"):
                self.landmark_residual[j] = False
        if "onset_fold_coef" in self.landmark_names:
            j = self.landmark_names.index("onset_fold_coef")
            rel = base["l_res"][j] * norm["l_std"][j] / max(abs(norm["l_mean"][j]), 1e-12)
            if not rel <= FOLD_LAW_MAX_RESIDUAL:
                present = list(norm.get("l_present", [True] * len(self.landmark_names)))
                for k, name in enumerate(self.landmark_names):
                    if name in FOLD_LAW_TERMS:
                        present[k] = False
                norm["l_present"] = present
        self.set_normalization(norm)

    def baseline_kinks(self) -> dict:
        """The landmark baseline's kinks, in physical units: {landmark: (design parameter,
        value)}, where the baseline is the larger (or smaller) of two smooth fits meeting at
        that value of that parameter (:func:`~surrogate.landmarks.landmark_baseline`; e.g. the
        disk radius where the skew, and so the slider's asymmetry, changes sign)."""
        places = kink_places(self.design_inputs, *(b.detach().cpu().numpy() for b in (
            self.l_kink_axis, self.l_kink_at, self.d_mean, self.d_std)))
        return {self.landmark_names[j]: place for j, place in places.items()}

    # -- forward ------------------------------------------------------------------------
    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Normalized inputs (N, n_in) -> (N, n_targets + 1): normalized targets, stability logit."""
        return self.net(x)

    @torch.no_grad()
    def predict_physical(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Physical inputs (N, n_in) -> (physical targets (N, n_targets), P(stable) (N,))."""
        out = self((x - self.x_mean) / self.x_std)
        return out[:, :-1] * self.y_std + self.y_mean, torch.sigmoid(out[:, -1])

    @torch.no_grad()
    def landmarks_physical(self, d: torch.Tensor) -> torch.Tensor:
        """Physical design parameters (N, n_design), columns ``design_inputs`` -> the
        :data:`~surrogate.landmarks.LANDMARKS` (N, n_landmarks) in nm."""
        return _landmarks_physical(self, design_features(self.design_inputs, d))

    def landmark_head(self, zn: torch.Tensor, base: torch.Tensor | None = None) -> torch.Tensor:
        """Normalized log design (N, n_design) -> normalized landmarks (N, n_landmarks)
        (``base``: :meth:`landmark_baseline` at ``zn``, if known)."""
        return _landmark_head(self, zn, base)

    def landmark_baseline(self, zn: torch.Tensor) -> torch.Tensor:
        """The head's closed-form part alone (no learned residual), same shapes."""
        return _landmark_baseline(self, zn)


class HParams(dict):
    """Hyperparameters as a dict that also reads as attributes (``hparams.normalization``),
    as Lightning's ``AttributeDict`` does for a :class:`~surrogate.model.SurrogateMLP`."""

    def __getattr__(self, key):
        try:
            return self[key]
        except KeyError:
            raise AttributeError(key) from None


class MemberNet(MemberBase, nn.Module):
    """A member for prediction: :class:`MemberBase` as a plain ``nn.Module``, built from the
    hyperparameters a saved surrogate records (keys of :data:`HPARAM_DEFAULTS`)."""

    def __init__(self, **hparams):
        unknown = sorted(set(hparams) - set(HPARAM_DEFAULTS))
        if unknown:
            raise TypeError(f"unknown hyperparameter(s) {unknown}; known: {sorted(HPARAM_DEFAULTS)}")
        super().__init__()
        self.hparams = HParams({**HPARAM_DEFAULTS, **hparams})
        self._build(self.hparams)


class _Stacked(nn.Module):
    """The same MLP of K members as stacked weights: one batched matmul per layer."""

    def __init__(self, nets: list[nn.Sequential], activation: str):
        super().__init__()
        # in place where torch has it (inference only: no autograd through the stack)
        self.act = nn.SiLU(inplace=True) if activation == "silu" else (
            nn.ReLU(inplace=True) if activation == "relu" else ACTIVATIONS[activation]())
        lins = [[mod for mod in net if isinstance(mod, nn.Linear)] for net in nets]
        self.weights = nn.ParameterList(
            [nn.Parameter(torch.stack([ls[i].weight.detach().T for ls in lins]), requires_grad=False)
             for i in range(len(lins[0]))])
        self.biases = nn.ParameterList(
            [nn.Parameter(torch.stack([ls[i].bias.detach()[None, :] for ls in lins]), requires_grad=False)
             for i in range(len(lins[0]))])

    def forward(self, h: torch.Tensor) -> torch.Tensor:
        """(K, N, n_in) -> (K, N, n_out)"""
        last = len(self.weights) - 1
        for i, (w, b) in enumerate(zip(self.weights, self.biases)):
            h = torch.baddbmm(b, h, w)
            if i < last:
                h = self.act(h)
        return h


class StackedEnsemble(nn.Module):
    """K members with the same architecture evaluated together (fast on CPU).

    ``forward`` takes *physical* inputs (N, n_in) (or (K, N, n_in)) and returns physical
    targets (K, N, n_targets) and stability logits (K, N); ``landmarks`` takes physical
    design parameters (N, n_design) and returns the landmarks (K, N, n_landmarks)."""

    def __init__(self, members: list[MemberBase]):
        super().__init__()
        if not members:
            raise ValueError("an ensemble needs at least one member")
        keys = ("hidden", "layers", "activation", "landmark_hidden", "landmark_layers")
        hp = members[0].hparams
        for m in members[1:]:
            if [m.hparams.get(k) for k in keys] + [m.inputs, m.targets, m.landmark_names, m.fold_law] != [
                    hp.get(k) for k in keys] + [members[0].inputs, members[0].targets, members[0].landmark_names,
                                                members[0].fold_law]:
                raise ValueError("ensemble members must share architecture, inputs, targets, landmarks and fold law")
        self.net = _Stacked([m.net for m in members], hp["activation"])
        self.landmark_net = _Stacked([m.landmark_net for m in members], hp["activation"])
        self.design_inputs, self.landmark_names = members[0].design_inputs, members[0].landmark_names
        self.fold_law = members[0].fold_law
        self.register_buffer("landmark_log", members[0].landmark_log.clone())
        self.register_buffer("fold_power", members[0].fold_power.clone(), persistent=False)
        self.register_buffer("l_present", torch.stack([m.l_present for m in members])[:, None, :])  # (K, 1, n)
        for k in ("x_mean", "x_std", "y_mean", "y_std", "d_mean", "d_std", "l_mean", "l_std", "l_res", "l_kink_at",
                  "landmark_residual"):
            self.register_buffer(k, torch.stack([getattr(m, k).detach() for m in members])[:, None, :])  # (K, 1, n)
        for k in ("l_kink_axis", "l_kink_w"):
            self.register_buffer(k, torch.stack([getattr(m, k).detach() for m in members]))  # (K, ., n_landmarks)
        self.l_poly_degree = max(m.l_poly_degree for m in members)
        n_terms = len(poly_terms(len(self.design_inputs), self.l_poly_degree))
        polys = [torch.cat([m.l_poly.detach(), torch.zeros(n_terms - len(m.l_poly), m.l_poly.shape[1])])
                 for m in members]  # lower degrees first: pad a lower-degree member with zeros
        self.register_buffer("l_poly", torch.stack(polys))  # (K, n_terms, n_landmarks)
        n_gp = max(m.l_gp_z.shape[0] for m in members)  # pad a member with fewer designs with zero weights
        self.register_buffer("l_gp_scale", torch.stack([m.l_gp_scale for m in members]))
        for k in ("l_gp_z", "l_gp_weight"):
            self.register_buffer(k, torch.stack([torch.cat([getattr(m, k), getattr(m, k).new_zeros(
                n_gp - m.l_gp_z.shape[0], getattr(m, k).shape[1])]) for m in members]))  # (K, n, .)

    @property
    def k(self) -> int:
        return self.x_mean.shape[0]

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        if x.dim() == 2:
            x = x.unsqueeze(0).expand(self.k, -1, -1)
        h = self.net((x - self.x_mean) / self.x_std)
        return h[..., :-1] * self.y_std + self.y_mean, h[..., -1]

    def landmarks(self, d: torch.Tensor) -> torch.Tensor:
        return _landmarks_physical(self, design_features(self.design_inputs, d).unsqueeze(0).expand(self.k, -1, -1))


def _landmark_head(m, zn: torch.Tensor, base: torch.Tensor | None = None) -> torch.Tensor:
    """The landmark head of a member or a stacked ensemble ``m`` (same attribute names):
    normalized log design (..., n_design) -> normalized landmarks (..., n_landmarks), the
    baseline (polynomial, kinks and kriging, :func:`~surrogate.landmarks.baseline_value`) plus the
    MLP's residual in units of the baseline's residual RMS, where the member keeps one
    (``landmark_residual``: :func:`surrogate.training.choose_landmark_residuals`)."""
    return (_landmark_baseline(m, zn) if base is None else base) + m.landmark_net(zn) * m.l_res * m.landmark_residual


def _landmark_baseline(m, zn: torch.Tensor) -> torch.Tensor:
    """The closed-form part of :func:`_landmark_head`: polynomial, kinks and kriging."""
    return baseline_value(zn, m.l_poly, m.l_poly_degree, m.l_kink_axis, m.l_kink_at, m.l_kink_w,
                          (m.l_gp_z, m.l_gp_scale, m.l_gp_weight))


def _landmarks_physical(m, log_d: torch.Tensor) -> torch.Tensor:
    """Log design (..., n_design) -> landmarks in nm (..., n_landmarks) (onset and end TP
    fitted in log; NaN for a landmark none of the training designs had)."""
    z = _landmark_head(m, (log_d - m.d_mean) / m.d_std) * m.l_std + m.l_mean
    z = torch.where(m.landmark_log, torch.exp(z), z)
    if bool(m.fold_power.any()):  # a wide fold law's coefficients: fitted times TP_A^p
        z = z * torch.exp(-m.fold_power * torch.log(z[..., m.landmark_names.index("onset_tp_nm"), None]))
    return torch.where(m.l_present, z, torch.full_like(z, math.nan))  # none in the training data: none
