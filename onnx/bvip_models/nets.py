"""The learned architectures of the paper (CNN, LSTM, TCN) and the normalising wrapper they share.

Every exported model takes physical units in and gives physical units out: the normalisation is a
fixed affine layer inside the graph, so the Rust side never needs to know it (the sidecar still
records it). Layout: inputs [batch, time, channel], outputs [batch, channel] for a window model and
[batch, time, channel] for the TCN's sequence form.
"""

import copy

import torch
import torch.nn.functional as F
from torch import nn
from torch.nn.utils import parametrize
from torch.nn.utils.parametrizations import weight_norm

from . import spec


class Normalized(nn.Module):
    """(x - in_mean) / in_std -> core -> y * out_std + out_mean, with the constants as buffers."""

    def __init__(self, core, in_mean, in_std, out_mean, out_std):
        super().__init__()
        self.core = core
        self.register_buffer("in_mean", torch.as_tensor(in_mean, dtype=torch.float32))
        self.register_buffer("in_std", torch.as_tensor(in_std, dtype=torch.float32))
        self.register_buffer("out_mean", torch.as_tensor(out_mean, dtype=torch.float32))
        self.register_buffer("out_std", torch.as_tensor(out_std, dtype=torch.float32))

    def forward(self, x):
        return self.core((x - self.in_mean) / self.in_std) * self.out_std + self.out_mean

    def normalized_forward(self, x):
        """The core's output in normalised units, for the loss."""
        return self.core((x - self.in_mean) / self.in_std)


class Cnn(nn.Module):
    """Two valid 1-D convolutions (8 and 16 channels, kernel 3, ReLU), then one fully connected layer."""

    def __init__(self, c_in, c_out, window):
        super().__init__()
        self.conv1 = nn.Conv1d(c_in, 8, 3)
        self.conv2 = nn.Conv1d(8, 16, 3)
        self.fc = nn.Linear(16 * (window - 4), c_out)

    def forward(self, x):
        h = x.transpose(1, 2)
        h = torch.relu(self.conv1(h))
        h = torch.relu(self.conv2(h))
        return self.fc(h.flatten(1))


class Lstm(nn.Module):
    """Three stacked unidirectional LSTM layers of 16 units; the last step's output through one fully
    connected layer."""

    def __init__(self, c_in, c_out):
        super().__init__()
        self.lstm = nn.LSTM(c_in, 16, num_layers=3, batch_first=True)
        self.fc = nn.Linear(16, c_out)

    def forward(self, x):
        # Explicit zero initial states sized from the input: the exported graph then takes any batch
        # (without them the exporter bakes a batch of 1 into the LSTM's initial state).
        zeros = x.new_zeros(self.lstm.num_layers, x.shape[0], self.lstm.hidden_size)
        h, _ = self.lstm(x, (zeros, zeros))
        return self.fc(h[:, -1, :])


class CausalConv(nn.Module):
    """A dilated causal convolution written as left padding followed by a valid convolution: the form
    that exports with a dynamic time axis and streams in tract-pulse."""

    def __init__(self, c_in, c_out, kernel, dilation, norm=True):
        super().__init__()
        self.pad = (kernel - 1) * dilation
        conv = nn.Conv1d(c_in, c_out, kernel, dilation=dilation)
        self.conv = weight_norm(conv) if norm else conv

    def forward(self, x):
        return self.conv(F.pad(x, (self.pad, 0)))

    def newest_tap(self):
        """The weights [C_out, C_in] applied to the input at the output's own step (kernel index k - 1):
        the only path by which that step's input reaches it."""
        return self.conv.weight[:, :, -1]

    def strided(self, x, stride):
        """This convolution at every `stride`-th step of `x` from its first, where `x` is its input taken
        every `dilation / stride`-th step."""
        k = self.conv.kernel_size[0]
        return F.conv1d(F.pad(x, ((k - 1) * stride, 0)), self.conv.weight, self.conv.bias, stride=stride, dilation=stride)


class TemporalBlock(nn.Module):
    """RoNIN-TCN's block: two weight-normalised causal dilated convolutions with PReLU and dropout,
    plus a residual (a 1x1 projection where the channel count changes)."""

    def __init__(self, c_in, c_out, kernel, dilation, dropout, norm=True):
        super().__init__()
        self.conv1 = CausalConv(c_in, c_out, kernel, dilation, norm)
        self.act1 = nn.PReLU(c_out)
        self.drop1 = nn.Dropout(dropout)
        self.conv2 = CausalConv(c_out, c_out, kernel, dilation, norm)
        self.act2 = nn.PReLU(c_out)
        self.drop2 = nn.Dropout(dropout)
        self.residual = nn.Conv1d(c_in, c_out, 1) if c_in != c_out else nn.Identity()
        self.act = nn.PReLU(c_out)

    def forward(self, x, slopes=False):
        """The block's output; with `slopes`, also each PReLU's derivative at its pre-activation (act1,
        act2, act), for `pullback` (dropout is not differentiated: that is for a model in eval mode)."""
        pre1 = self.conv1(x)
        h = self.drop1(self.act1(pre1))
        pre2 = self.conv2(h)
        h = self.drop2(self.act2(pre2))
        pre = h + self.residual(x)
        out = self.act(pre)
        if not slopes:
            return out
        return out, (_prelu_slope(self.act1, pre1), _prelu_slope(self.act2, pre2), _prelu_slope(self.act, pre))

    def pullback(self, g, slopes):
        """Cotangents `g` [J, C_out, T] of the output at each step carried back to the input at that same
        step, [J, C_in, T], given the slopes `forward` returned. Causal convolutions reach their own step
        only through their newest tap, so each one's transposed newest tap is all it takes."""
        m1, m2, m = slopes
        g = g * m
        if isinstance(self.residual, nn.Conv1d):
            skip = _pointwise(g, self.residual.weight[:, :, 0].t())
        else:
            skip = g
        g = _pointwise(g * m2, self.conv2.newest_tap().t())
        return _pointwise(g * m1, self.conv1.newest_tap().t()) + skip

    def strided(self, x, stride):
        """The block's output at every `stride`-th step of `x` counting back from the last, where `x` is
        its input taken every `dilation / stride`-th step."""
        x = x[:, :, (x.shape[-1] - 1) % stride :]
        h = self.drop1(self.act1(self.conv1.strided(x, stride)))
        h = self.drop2(self.act2(self.conv2.strided(h, 1)))
        if isinstance(self.residual, nn.Conv1d):
            r = F.conv1d(x, self.residual.weight, self.residual.bias, stride=stride)
        else:
            r = F.max_pool1d(x, 1, stride=stride)
        return self.act(h + r)


class Tcn(nn.Module):
    """RoNIN-TCN: six temporal blocks (channels 32 ... 36, kernel 3, dilations 1 ... 32), a 1x1 conv
    head. `forward` gives the last step [N, C_out] (the window contract), computing only what that step
    reads; `sequence` gives every step [N, T, C_out] (training, and the streamable export)."""

    def __init__(self, c_in, c_out, channels=spec.TCN_CHANNELS, kernel=spec.TCN_KERNEL, dropout=0.2, norm=True):
        super().__init__()
        blocks = []
        prev = c_in
        for i, c in enumerate(channels):
            blocks.append(TemporalBlock(prev, c, kernel, 2**i, dropout, norm))
            prev = c
        self.blocks = nn.Sequential(*blocks)
        self.head = nn.Conv1d(prev, c_out, 1)

    def sequence(self, x):
        return self.head(self.blocks(x.transpose(1, 2))).transpose(1, 2)

    def forward(self, x):
        # The last step only, each block computed at the stride its output is read at. Block i (dilation
        # 2^i) reads its input only at steps T-1 - m 2^i, and its output is read at every 2^(i+1)-th step;
        # so block i > 0 runs at stride 2 on the block before, whose output is at stride 2^(i-1). The same
        # products as `sequence(x)[:, -1, :]`, about a sixth of the work at the receptive field (the window
        # models are exported in this form; the sequence form streams). Strided convolutions, not strided
        # slices: tract 0.23.10's optimiser miscomputes the latter in this graph.
        h = x.transpose(1, 2)
        for i, block in enumerate(self.blocks):
            h = block.strided(h, 1 if i == 0 else 2)
        return self.head(h[:, :, -1:])[:, :, 0]


def without_weight_norm(model, task):
    """A plain copy of a normalised TCN: the same network built without weight norm, each weight set to
    the normalised weight g v / |v| (for saving — a weight-normalised module does not pickle — and for
    export). A model without weight norm is simply copied."""
    if not any(parametrize.is_parametrized(m) for m in model.modules()):
        return copy.deepcopy(model).eval()
    twin = Normalized(
        Tcn(len(task.inputs), len(task.outputs), norm=False),
        *[getattr(model, k) for k in ("in_mean", "in_std", "out_mean", "out_std")],
    )
    with torch.no_grad():
        for name, param in twin.named_parameters():
            source = model
            for part in name.split("."):
                source = getattr(source, part)
            param.copy_(source)
    return twin.eval()


class Sequence(nn.Module):
    """A normalised TCN exposed in its sequence form: [1, T, C_in] -> [1, T, C_out]."""

    def __init__(self, normalized):
        super().__init__()
        self.n = normalized

    def forward(self, x):
        n = self.n
        return n.core.sequence((x - n.in_mean) / n.in_std) * n.out_std + n.out_mean


def build(arch, task, window):
    """A fresh core network of a learned architecture."""
    c_in, c_out = len(task.inputs), len(task.outputs)
    if arch == "cnn":
        return Cnn(c_in, c_out, window)
    if arch == "lstm":
        return Lstm(c_in, c_out)
    if arch == "tcn":
        return Tcn(c_in, c_out)
    raise ValueError(f"unknown learned architecture {arch!r}")


def _prelu_slope(act, pre):
    """The derivative of the PReLU `act` at `pre` [N, C, T]: 1 where pre > 0, the channel's slope a
    where pre < 0 — (1 + a)/2 + (1 - a)/2 · sign(pre) (the mean at pre = 0, a kink, where any value
    in [a, 1] is a subgradient). Element-wise passes only: a comparison and a select cost tract ten
    times more, and this form lets tract keep the streamed convolutions step-major."""
    a = act.weight.view(-1, 1) if act.num_parameters > 1 else act.weight
    return (1 + a) / 2 + (1 - a) / 2 * torch.sign(pre)


def _pointwise(t, weight):
    """A 1x1 convolution without bias, `weight` [C_out, C_in], of lanes `t` [J, C_in, T]."""
    return F.conv1d(t, weight.unsqueeze(-1))


class SequenceJacobian(nn.Module):
    """A normalised TCN's sequence form with, at every step t, the Jacobian of its output there with
    respect to its input row at that same step: [1, T, C_in] -> ([1, T, C_out], [1, T, C_out * C_in]),
    the Jacobian row-major (output o, input i at o * C_in + i), in physical units.

    Reverse-mode differentiation written into the graph, one batch lane per output (C_out lanes, fewer
    than the C_in a forward-mode tangent needs). The convolutions are causal, so the row at t reaches the
    output at t only through each convolution's newest tap: the pullback is a 1x1 convolution with that
    tap's transposed weights, scaled by each PReLU's slope at the step's pre-activation. Every operation
    is pointwise in time, so this form streams as the plain one does, with the same state; the velocity
    is the plain sequence form's, op for op."""

    def __init__(self, normalized):
        super().__init__()
        self.n = normalized

    def forward(self, x):
        n = self.n
        h = ((x - n.in_mean) / n.in_std).transpose(1, 2)
        slopes = []
        for block in n.core.blocks:
            h, s = block(h, slopes=True)
            slopes.append(s)
        y = n.core.head(h).transpose(1, 2) * n.out_std + n.out_mean
        # The head's cotangent, lane o = ∂y_o/∂h scaled to physical units: [C_out, C, 1].
        g = (n.core.head.weight[:, :, 0] * n.out_std.unsqueeze(-1)).unsqueeze(-1)
        for block, s in zip(reversed(n.core.blocks), reversed(slopes)):
            g = block.pullback(g, s)
        # [C_out, C_in, T] -> [T, C_out, C_in], per physical input -> [1, T, C_out * C_in]
        jac = g.permute(2, 0, 1) / n.in_std
        return y, jac.reshape(1, -1, y.shape[-1] * x.shape[-1])
