"""Feature extractor for a window of past decisions: stacked CNN with diverse filter widths and highway layers."""

import math
import warnings
from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import torch as th
from gymnasium import spaces
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from torch import nn
from torch.nn import functional as F

#: Largest batch the extractor evaluates with one im2col matmul (see ``HistoryCNNHighway.forward``).
_IM2COL_MAX_BATCH = 128


class Highway(nn.Module):
    """
    One highway layer (Srivastava et al., 2015): ``y = H(x) * T(x) + (1 - T(x)) * x`` with
    ``H = ReLU(W_h x + b_h)`` and the transform gate ``T = sigmoid(W_t x + b_t)``.

    The weights are plain parameters applied with ``F.linear`` rather than ``nn.Linear`` modules, so that
    SB3's orthogonal initialisation (``BasePolicy.init_weights``, which zeroes the bias of every ``nn.Linear``)
    leaves the negative gate bias alone and the layer keeps starting close to the identity.

    :param size: input and output width
    :param gate_bias: initial value of ``b_t``; negative means "carry the input" at the start
    """

    def __init__(self, size: int, gate_bias: float = -2.0) -> None:
        super().__init__()
        self.size = size
        self.gate_bias_init = gate_bias
        self.weight_h = nn.Parameter(th.empty(size, size))
        self.bias_h = nn.Parameter(th.empty(size))
        self.weight_t = nn.Parameter(th.empty(size, size))
        self.bias_t = nn.Parameter(th.empty(size))
        self.reset_parameters()

    def reset_parameters(self) -> None:
        """Initialise as ``nn.Linear`` does, then set the gate bias."""
        bound = 1.0 / math.sqrt(self.size)
        for weight, bias in ((self.weight_h, self.bias_h), (self.weight_t, self.bias_t)):
            nn.init.kaiming_uniform_(weight, a=math.sqrt(5))
            nn.init.uniform_(bias, -bound, bound)
        nn.init.constant_(self.bias_t, self.gate_bias_init)

    def forward(self, x: th.Tensor) -> th.Tensor:
        transform = F.relu(F.linear(x, self.weight_h, self.bias_h))
        gate = th.sigmoid(F.linear(x, self.weight_t, self.bias_t))
        return transform * gate + (1.0 - gate) * x

    def extra_repr(self) -> str:
        return f"size={self.size}, gate_bias_init={self.gate_bias_init}"


def _check_int(name: str, value: Any, low: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise TypeError(f"{name} must be an int >= {low}, got {type(value).__name__} ({value!r})")
    if value < low:
        raise ValueError(f"{name} must be >= {low}, got {value}")
    return value


class HistoryCNNHighway(BaseFeaturesExtractor):
    """
    Stacked CNN over a history window of ``nu`` decisions with ``F`` features each, followed by highway layers
    (DRACO2 paper, "The RL Algorithm": "stacked CNN with diverse filter widths ... highway structure similar to
    the SeqGAN discriminator").

    For an observation ``(batch, nu, F)`` and every filter width ``w``: a ``Conv1d`` over time with
    ``n_filters[w]`` channels and kernel ``w`` spanning all ``F`` features, ReLU, max-pool over the
    ``nu - w + 1`` positions. The pooled channels of all widths are concatenated (``C`` features), passed
    through ``highway_layers`` highway layers of width ``C``, dropout, and ``Linear(C, features_dim)`` + ReLU.

    A 1-D ``(F,)`` observation is treated as a window of ``nu = 1``. **Widths larger than ``nu`` are dropped
    with a ``UserWarning``** (they would see no complete window); the kept widths are in ``self.filter_widths``.
    This lets the defaults work for any ``nu`` (width 1 always fits).

    Default size, for ``nu = 16`` and ``F = 11`` (the engine's feature count): 5 widths x 32 filters,
    ``C = 160``, **78,976 parameters** (convolutions 6,848; highway 51,520; output layer 20,608).
    :meth:`original_sizes` reproduces the original implementation's trunk (~1.14 M parameters).

    :param observation_space: a ``spaces.Box`` of shape ``(nu, F)`` or ``(F,)``
    :param features_dim: output width (>= 1)
    :param filter_widths: convolution widths over time (each >= 1, at least one)
    :param n_filters: number of filters, one int for every width or one per width (each >= 1)
    :param highway_layers: number of highway layers (>= 0)
    :param dropout: dropout probability before the output layer, in ``[0, 1)``
    :param highway_gate_bias: initial bias of the highway transform gates (negative: start near identity)
    """

    def __init__(
        self,
        observation_space: gym.Space,
        features_dim: int = 128,
        filter_widths: Sequence[int] = (1, 2, 3, 5, 8),
        n_filters: int | Sequence[int] = 32,
        highway_layers: int = 1,
        dropout: float = 0.0,
        highway_gate_bias: float = -2.0,
    ) -> None:
        if not isinstance(observation_space, spaces.Box) or len(observation_space.shape) not in (1, 2):
            raise ValueError(
                f"observation_space must be a 1-D (F,) or 2-D (nu, F) spaces.Box, got {observation_space!r}"
            )
        _check_int("features_dim", features_dim, 1)
        if len(observation_space.shape) == 2:
            nu, n_features = (int(n) for n in observation_space.shape)
        else:
            nu, n_features = 1, int(observation_space.shape[0])
        if nu < 1 or n_features < 1:
            raise ValueError(
                f"observation_space must have nu >= 1 and F >= 1, got shape {observation_space.shape}"
            )
        if isinstance(filter_widths, (str, bytes)) or not isinstance(filter_widths, Sequence):
            raise TypeError(f"filter_widths must be a sequence of ints >= 1, got {filter_widths!r}")
        widths = [_check_int("filter_widths[...]", w, 1) for w in filter_widths]
        if not widths:
            raise ValueError("filter_widths must hold at least one width, got an empty sequence")
        if isinstance(n_filters, int) and not isinstance(n_filters, bool):
            filters = [_check_int("n_filters", n_filters, 1)] * len(widths)
        elif isinstance(n_filters, Sequence) and not isinstance(n_filters, (str, bytes)):
            if len(n_filters) != len(widths):
                raise ValueError(
                    f"n_filters must be one int or one per filter width ({len(widths)} for filter_widths="
                    f"{tuple(widths)}), got {len(n_filters)} values: {tuple(n_filters)}"
                )
            filters = [_check_int("n_filters[...]", n, 1) for n in n_filters]
        else:
            raise TypeError(f"n_filters must be an int or a sequence of ints >= 1, got {n_filters!r}")
        _check_int("highway_layers", highway_layers, 0)
        if isinstance(dropout, bool) or not isinstance(dropout, (int, float)) or not 0.0 <= dropout < 1.0:
            raise ValueError(f"dropout must be a float in [0, 1), got {dropout!r}")
        if not isinstance(highway_gate_bias, (int, float)) or not math.isfinite(highway_gate_bias):
            raise ValueError(f"highway_gate_bias must be a finite float, got {highway_gate_bias!r}")

        kept = [(w, n) for w, n in zip(widths, filters) if w <= nu]
        dropped = [w for w in widths if w > nu]
        if dropped:
            warnings.warn(
                f"HistoryCNNHighway: filter widths {dropped} are larger than the history length nu={nu} and "
                f"are dropped; kept widths {[w for w, _ in kept]}",
                UserWarning,
                stacklevel=2,
            )
        if not kept:
            raise ValueError(f"filter_widths must contain at least one width <= nu={nu}, got {tuple(widths)}")

        super().__init__(observation_space, features_dim)
        self.nu = nu
        self.n_features = n_features
        self.filter_widths = tuple(w for w, _ in kept)
        self.n_filters = tuple(n for _, n in kept)
        self.n_channels = sum(self.n_filters)
        self.convs = nn.ModuleList(
            nn.Conv1d(n_features, n, kernel_size=w) for w, n in zip(self.filter_widths, self.n_filters)
        )
        self._w_max = max(self.filter_widths)
        valid = th.zeros(nu, self.n_channels)
        start = 0
        for w, n in zip(self.filter_widths, self.n_filters):
            valid[: nu - w + 1, start : start + n] = 1.0
            start += n
        # A buffer (not saved: rebuilt from the sizes) so that it follows the module to its device.
        self._valid: th.Tensor | None
        self.register_buffer("_valid", None if bool(valid.all()) else valid, persistent=False)
        self.highways = nn.Sequential(
            *(Highway(self.n_channels, gate_bias=float(highway_gate_bias)) for _ in range(highway_layers))
        )
        self.dropout = nn.Dropout(p=float(dropout))
        self.output = nn.Sequential(nn.Linear(self.n_channels, features_dim), nn.ReLU())

    def forward(self, observations: th.Tensor) -> th.Tensor:
        """
        :param observations: shape ``(batch, nu, F)``, or ``(batch, F)`` for ``nu = 1``
        :return: features, shape ``(batch, features_dim)``
        """
        batch = observations.shape[0] if observations.dim() > 1 else 1
        x = observations.reshape(batch, self.nu, self.n_features)
        if batch > _IM2COL_MAX_BATCH:
            xt = x.transpose(1, 2)  # (batch, F, nu): F channels
            pooled = th.cat([F.relu(conv(xt)).amax(dim=-1) for conv in self.convs], dim=-1)
            return self.output(self.dropout(self.highways(pooled)))
        # Small batches (acting): all widths in one matmul over the unfolded windows (im2col), one call instead
        # of one Conv1d per width, about twice as fast; large batches (training) are faster with Conv1d. The
        # Conv1d modules hold the parameters either way: their kernels are zero-padded on the right to the widest
        # width, and the positions where a narrower kernel would overhang the window are masked before the max
        # pool (ReLU outputs are >= 0, so 0 is neutral). Both paths agree to float rounding.
        w_max = self._w_max
        if w_max > 1:
            x = F.pad(x, (0, 0, 0, w_max - 1))
        cols = x.unfold(1, w_max, 1).reshape(
            batch, self.nu, self.n_features * w_max
        )  # (batch, nu, F * w_max)
        convs: list[nn.Conv1d] = list(self.convs)  # type: ignore[arg-type]
        weight = th.cat([F.pad(c.weight, (0, w_max - c.kernel_size[0])) for c in convs], dim=0)
        bias = th.cat([c.bias for c in convs if c.bias is not None])
        y = F.relu(F.linear(cols, weight.reshape(self.n_channels, -1), bias))  # (batch, nu, C)
        if self._valid is not None:
            y = y * self._valid
        features = self.highways(y.amax(dim=1))
        return self.output(self.dropout(features))

    @staticmethod
    def original_sizes(nu: int = 30) -> dict[str, Any]:
        """
        Keyword arguments that reproduce the original implementation's trunk sizes: widths 1, 3, ..., 29,
        32 filters for ``w = 1``, 64 for ``w = 3..15``, 32 for ``w = 17..29`` (704 channels), one highway layer,
        128 features. With ``nu = 30`` that is 1,138,880 parameters for ``F = 6`` and 1,148,096 for ``F = 7``
        (the original's 1,140,348 / 1,149,564 include BatchNorm layers that are not reproduced, nor are its
        sigmoid output and its frozen input BatchNorm). Widths larger than ``nu`` are left out.

        :param nu: history length (>= 1)
        :return: kwargs for ``HistoryCNNHighway`` (use as ``features_extractor_kwargs``)
        """
        _check_int("nu", nu, 1)
        widths = [w for w in range(1, 30, 2) if w <= nu]
        filters = [32 if w == 1 else 64 if w <= 15 else 32 for w in widths]
        return {
            "features_dim": 128,
            "filter_widths": tuple(widths),
            "n_filters": tuple(filters),
            "highway_layers": 1,
            "dropout": 0.0,
        }
