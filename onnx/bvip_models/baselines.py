"""The papers' baselines, in the same contract as the learned models ([N, W, C_in] -> [N, C_out],
physical units), so the runtime can swap any of them by config.

Our readings, since the cited papers leave details open:

* **Linear** (Chen et al. 2022): the person's next velocity is affine in the tension they receive now,
  v_{k+1} = A F_k + b, with no memory of earlier steps ("no time order"). A, b by least squares.
* **VDCM** (Chen et al. 2022): the robot's next velocity is its command discounted by a coefficient
  matrix plus a coupling to the tension it feels now, v_{k+1} = D u_k + G F_k + b (D 3x3, G 3x2), by
  least squares; again no memory.
* **GeoC** (Nanavati et al. 2019): a geometric coupling model. The person heads for a pull point along
  the leash, so their heading is a blend of the pull direction (F_h) and their current motion,
  h = normalize(a F^ + (1 - a) v^); their speed relaxes towards a speed set by the pull,
  s = s_k + b (c0 + c1 |F| - s_k); v_{k+1} = s h. a, b in (0, 1), c0, c1 fitted by Adam on the
  same loss as the learned models.
"""

import numpy as np
import torch
from torch import nn


def _last(x, channels):
    return x[:, -1, channels]


class Affine(nn.Module):
    """y = W z + b on chosen channels z of the window's last step."""

    def __init__(self, channels, weight, bias):
        super().__init__()
        self.channels = list(channels)
        self.register_buffer("weight", torch.as_tensor(weight, dtype=torch.float32))
        self.register_buffer("bias", torch.as_tensor(bias, dtype=torch.float32))

    def forward(self, x):
        return _last(x, self.channels) @ self.weight.T + self.bias


def fit_affine(inputs_last, targets, channels):
    """Least squares of targets [N, C_out] on the chosen channels of inputs_last [N, C_in]."""
    z = inputs_last[:, channels].astype(np.float64)
    design = np.concatenate([z, np.ones((len(z), 1))], axis=1)
    coef, *_ = np.linalg.lstsq(design, targets.astype(np.float64), rcond=None)
    return Affine(channels, coef[:-1].T, coef[-1])


class GeoC(nn.Module):
    """Nanavati et al.'s geometric coupling, as read above. Channels: v_x, v_y, F_x, F_y."""

    def __init__(self):
        super().__init__()
        self.blend_logit = nn.Parameter(torch.tensor(0.0))
        self.rate_logit = nn.Parameter(torch.tensor(-2.0))
        self.speed0 = nn.Parameter(torch.tensor(0.5))
        self.speed_per_n = nn.Parameter(torch.tensor(0.02))

    def forward(self, x):
        v = x[:, -1, 0:2]
        f = x[:, -1, 2:4]
        eps = 1e-6
        v_hat = v / (v.norm(dim=1, keepdim=True) + eps)
        f_norm = f.norm(dim=1, keepdim=True)
        f_hat = f / (f_norm + eps)
        a = torch.sigmoid(self.blend_logit)
        h = a * f_hat + (1 - a) * v_hat
        h = h / (h.norm(dim=1, keepdim=True) + eps)
        s = v.norm(dim=1, keepdim=True)
        target = self.speed0 + self.speed_per_n * f_norm
        s_next = s + torch.sigmoid(self.rate_logit) * (target - s)
        return s_next * h

    def readable(self):
        return {
            "blend": float(torch.sigmoid(self.blend_logit)),
            "rate": float(torch.sigmoid(self.rate_logit)),
            "speed0_mps": float(self.speed0),
            "speed_per_n_mps": float(self.speed_per_n),
        }
