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
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import torch
from torch import nn

KINDS = ("mlp", "lstm", "cnn")
DEFAULT_HIDDEN = {"mlp": 1024, "lstm": 128, "cnn": 512}


@dataclass(frozen=True)
class ModelConfig:
    kind: str = "mlp"
    hidden: int = 1024
    window: int = 1             # frames per sample: 1 for the MLP, 100 for LSTM/CNN training

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ValueError(f"model {self.kind!r} is not one of {', '.join(KINDS)}")
        if self.hidden < 1 or self.window < 1:
            raise ValueError("hidden and window must be positive")
        if self.kind == "mlp" and self.window != 1:
            raise ValueError("the MLP reads one frame: window must be 1")
        if self.kind == "cnn" and self.window < 9:
            raise ValueError("the CNN needs a window of at least 9 frames (two 5x5 convolutions)")

    @classmethod
    def of(cls, kind: str, hidden: int | None = None, window: int | None = None) -> ModelConfig:
        return cls(kind, hidden or DEFAULT_HIDDEN[kind], window or (1 if kind == "mlp" else 100))

    def as_dict(self) -> dict:
        return asdict(self)

    @property
    def label(self) -> str:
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
            raise ValueError("the CNN needs at least 9 inputs per frame (two 5x5 convolutions)")
        flat = 6 * (window - 8) * (n_in - 8)
        self.fc = nn.Sequential(nn.Flatten(), nn.Linear(flat, hidden), nn.ReLU(), nn.Linear(hidden, hidden),
                                nn.ReLU(), nn.Linear(hidden, n_out))

    def forward(self, x: torch.Tensor) -> torch.Tensor:     # (B, T, n_in) -> (B, n_out)
        return self.fc(self.conv(x.unsqueeze(1)))


def build(config: ModelConfig, n_in: int, n_out: int = 6) -> nn.Module:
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
