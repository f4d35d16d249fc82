"""The paper's estimators (Shan & Pham 2024, Sec. V), each described by a ModelConfig.

Every network maps normalized inputs to a normalized wrench; `Estimator` wraps one with the
training split's normalization so that raw robot inputs go in and newtons / newton-metres
come out, which is what export writes.

- MLP: two hidden layers of `hidden` (256 / 512 / 1024), one frame in.
- LSTM: FC 256 -> 2 LSTM layers of `hidden` (128 / 256) -> FC; trained on windows, run frame
  by frame with carried state online.
- CNN: a (window x inputs) image -> 2 conv layers of 3 and 6 channels, 5x5 kernels -> 2 FC
  of 512.
ReLU activations throughout.

And the identified-model baseline the networks are measured against:

- linear: a linear-in-parameters model, F = W phi(x) + b, over physics-shaped features phi
  of one frame. The joint torques are linear in the currents, and what maps them to a
  tool wrench (the Jacobian) and what the gravity and friction add are smooth functions of
  q: phi holds the inputs, the velocity signs s = tanh(q̇ / 0.01 rad/s) (Coulomb friction),
  a trigonometric basis t of q (sin, cos of each joint and of q2 + q3), the products of the
  currents and of s with products of up to `degree - 1` elements of t, s times the currents
  (load-dependent friction), and products of up to `degree` elements of t (gravity). W is
  fitted in closed form (ridge, trainer.py).
"""

from __future__ import annotations

import itertools
from dataclasses import asdict, dataclass

import torch
from torch import nn

from ftcollect.errors import ModelConfigError

KINDS = ("mlp", "lstm", "cnn", "linear")
DEFAULT_HIDDEN = {"mlp": 1024, "lstm": 128, "cnn": 512, "linear": 1}
SIGN_VELOCITY = 0.01     # rad/s: the width of the velocity sign feature of the linear model


@dataclass(frozen=True)
class ModelConfig:
    kind: str = "mlp"
    hidden: int = 1024
    window: int = 1             # frames per sample: 1 for the MLP, 100 for LSTM/CNN training
    degree: int = 2             # linear model: most factors of its trigonometric basis in one feature

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ModelConfigError(f"model {self.kind!r} is not one of {', '.join(KINDS)}")
        if self.hidden < 1 or self.window < 1:
            raise ModelConfigError("hidden and window must be positive")
        if self.kind in ("mlp", "linear") and self.window != 1:
            raise ModelConfigError(f"the {self.kind} model reads one frame: window must be 1")
        if not 1 <= self.degree <= 3:
            raise ModelConfigError("degree must be 1, 2 or 3")
        if self.kind == "cnn" and self.window < 9:
            raise ModelConfigError("the CNN needs a window of at least 9 frames (two 5x5 convolutions)")

    @classmethod
    def of(cls, kind: str, hidden: int | None = None, window: int | None = None, degree: int = 2) -> ModelConfig:
        if kind not in KINDS:
            raise ModelConfigError(f"model {kind!r} is not one of {', '.join(KINDS)}")
        return cls(kind, hidden or DEFAULT_HIDDEN[kind], window or (1 if kind in ("mlp", "linear") else 100),
                   degree)

    def as_dict(self) -> dict:
        return asdict(self)

    @property
    def label(self) -> str:
        if self.kind == "linear":
            return f"linear (degree {self.degree})"
        return f"{self.kind.upper()} {self.hidden}" if self.kind != "cnn" else "CNN"


class MLP(nn.Module):
    def __init__(self, n_in: int, n_out: int, hidden: int) -> None:
        super().__init__()
        self.net = nn.Sequential(nn.Linear(n_in, hidden), nn.ReLU(), nn.Linear(hidden, hidden), nn.ReLU(),
                                 nn.Linear(hidden, n_out))

    def forward(self, x: torch.Tensor) -> torch.Tensor:     # (B, n_in) -> (B, n_out)
        return self.net(x)


class LSTMNet(nn.Module):
    def __init__(self, n_in: int, n_out: int, hidden: int) -> None:
        super().__init__()
        self.fc_in = nn.Sequential(nn.Linear(n_in, 256), nn.ReLU())
        self.lstm = nn.LSTM(256, hidden, num_layers=2, batch_first=True)
        self.fc_out = nn.Linear(hidden, n_out)

    def forward(self, x: torch.Tensor) -> torch.Tensor:     # (B, T, n_in) -> (B, n_out), last frame
        out, _ = self.lstm(self.fc_in(x))
        return self.fc_out(out[:, -1])

    def step(self, x: torch.Tensor, h: torch.Tensor, c: torch.Tensor
             ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """One frame (B, n_in) with carried state (2, B, hidden) each -> (wrench, h, c)."""
        out, (h, c) = self.lstm(self.fc_in(x).unsqueeze(1), (h, c))
        return self.fc_out(out[:, 0]), h, c


class CNN(nn.Module):
    def __init__(self, n_in: int, n_out: int, window: int, hidden: int = 512) -> None:
        super().__init__()
        self.conv = nn.Sequential(nn.Conv2d(1, 3, 5), nn.ReLU(), nn.Conv2d(3, 6, 5), nn.ReLU())
        if n_in < 9:
            raise ModelConfigError("the CNN needs at least 9 inputs per frame (two 5x5 convolutions)")
        flat = 6 * (window - 8) * (n_in - 8)
        self.fc = nn.Sequential(nn.Flatten(), nn.Linear(flat, hidden), nn.ReLU(), nn.Linear(hidden, hidden),
                                nn.ReLU(), nn.Linear(hidden, n_out))

    def forward(self, x: torch.Tensor) -> torch.Tensor:     # (B, T, n_in) -> (B, n_out)
        return self.fc(self.conv(x.unsqueeze(1)))


class DriveFeatures(nn.Module):
    """phi(z) of the linear model from normalized inputs z, the columns found by name.

    Every feature is a product of one to three columns of e = [z, s, t]: s the velocity
    signs, t the trigonometric basis of the arm's geometry, sin and cos of every joint angle
    and of q2 + q3 (joints 2 and 3 are parallel on an ortho-parallel arm, so the forearm's
    gravity and lever arms go with their sum). The index lists are fixed at construction, so
    the module traces and exports as a few gathers and products. `x_mean`, `x_std` (the
    input normalization, to recover raw q and q̇) are buffers, set by the trainer.
    """

    x_mean: torch.Tensor
    x_std: torch.Tensor
    v_index: torch.Tensor
    q_index: torch.Tensor
    forearm_index: torch.Tensor

    def __init__(self, inputs: tuple[str, ...], degree: int) -> None:
        super().__init__()
        from ftcollect.schemas.frames import CURRENT, Q, QD

        col = {name: k for k, name in enumerate(inputs)}
        n = len(inputs)
        current = [col[c] for c in CURRENT if c in col]
        q = [col[c] for c in Q if c in col]
        qd = [col[c] for c in QD if c in col]
        self.register_buffer("x_mean", torch.zeros(n))
        self.register_buffer("x_std", torch.ones(n))
        self.register_buffer("v_index", torch.tensor(qd, dtype=torch.long))
        self.register_buffer("q_index", torch.tensor(q, dtype=torch.long))
        self.forearm = ("q2" in col and "q3" in col)
        if self.forearm:
            self.register_buffer("forearm_index", torch.tensor([col["q2"], col["q3"]], dtype=torch.long))
        sign = list(range(n, n + len(qd)))
        trig = list(range(n + len(qd), n + len(qd) + 2 * len(q) + 2 * self.forearm))
        t_up = {d: list(itertools.combinations_with_replacement(trig, d)) for d in range(1, degree + 1)}
        lever = [m for d in range(1, degree) for m in t_up[d]]          # products of < degree
        terms: list[tuple[int, ...]] = [(k,) for k in [*range(n), *sign, *trig]]
        terms += [(a, *m) for a in current + sign for m in lever]       # joint torques x geometry
        terms += [(a, b) for a in sign for b in current]                # load-dependent friction
        terms += [m for d in range(2, degree + 1) for m in t_up[d]]     # gravity
        self.n_features = len(terms)
        self.arities = tuple(a for a in (1, 2, 3) if any(len(t) == a for t in terms))
        for arity in self.arities:
            idx = [t for t in terms if len(t) == arity]
            self.register_buffer(f"index{arity}", torch.tensor(idx, dtype=torch.long))

    def set_normalization(self, x_mean, x_std) -> None:
        self.x_mean.copy_(torch.as_tensor(x_mean, dtype=torch.float32))
        self.x_std.copy_(torch.as_tensor(x_std, dtype=torch.float32))

    def forward(self, z: torch.Tensor) -> torch.Tensor:      # (B, n_in) -> (B, n_features)
        raw = z * self.x_std + self.x_mean
        angles = raw[:, self.q_index]
        if self.forearm:
            angles = torch.cat([angles, raw[:, self.forearm_index].sum(1, keepdim=True)], dim=1)
        e = torch.cat([z, torch.tanh(raw[:, self.v_index] / SIGN_VELOCITY), torch.sin(angles), torch.cos(angles)],
                      dim=1)
        return torch.cat([e[:, getattr(self, f"index{a}")].prod(-1) for a in self.arities], dim=1)


class LinearModel(nn.Module):
    """W phi(z) + b: the identified-model baseline (weights from trainer.fit_ridge)."""

    def __init__(self, inputs: tuple[str, ...], n_out: int, degree: int) -> None:
        super().__init__()
        self.features = DriveFeatures(inputs, degree)
        self.linear = nn.Linear(self.features.n_features, n_out)
        nn.init.zeros_(self.linear.weight)      # the ridge prior of a new model: no weight
        nn.init.zeros_(self.linear.bias)

    def forward(self, x: torch.Tensor) -> torch.Tensor:     # (B, n_in) -> (B, n_out)
        return self.linear(self.features(x))


def build(config: ModelConfig, n_in: int, n_out: int = 6, inputs: tuple[str, ...] | None = None) -> nn.Module:
    if config.kind == "linear":
        if inputs is None or len(inputs) != n_in:
            raise ModelConfigError("the linear model needs the names of its inputs")
        return LinearModel(inputs, n_out, config.degree)
    if config.kind == "mlp":
        return MLP(n_in, n_out, config.hidden)
    if config.kind == "lstm":
        return LSTMNet(n_in, n_out, config.hidden)
    return CNN(n_in, n_out, config.window, config.hidden)


class Estimator(nn.Module):
    """Raw inputs -> wrench in N / Nm: the network with its normalization as buffers."""

    x_mean: torch.Tensor
    x_std: torch.Tensor
    y_mean: torch.Tensor
    y_std: torch.Tensor

    def __init__(self, net: nn.Module, x_mean, x_std, y_mean, y_std) -> None:
        super().__init__()
        self.net = net
        for name, value in (("x_mean", x_mean), ("x_std", x_std), ("y_mean", y_mean), ("y_std", y_std)):
            self.register_buffer(name, torch.as_tensor(value, dtype=torch.float32))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.net((x - self.x_mean) / self.x_std) * self.y_std + self.y_mean
