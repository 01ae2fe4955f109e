"""Training: normalisation, samplers, the paper's loss, early stopping, and the baselines' fits.

Loss (paper eq. 5-7): the L2 distance between positions integrated from predicted velocities,
x~_{k+1} = x~_k + v~_k T, and the positions integrated from the true velocities, both started from the
true position at the start of each segment of `spec.LOSS_SEGMENT` steps (0.2 s). Integrating over
short segments keeps the loss a position error, as the paper's, while a bias cannot pile up over a
whole sequence. Computed in normalised velocity units (the factor T drops out).
"""

import copy
import time

import numpy as np
import torch
from tqdm import tqdm

from . import baselines, data, nets, spec

#: Per-architecture budget: sequences per batch, batches per epoch, most epochs (a cap that early
#: stopping should reach first), starting learning rate.
#: The TCN trains sequence to sequence (as RoNIN does): each chunk predicts `TCN_OUTPUTS` steps past
#: its receptive field, which shares the convolutions across targets.
BUDGET = {
    "cnn": dict(batch=64, steps=300, epochs=30, lr=2e-3),
    "lstm": dict(batch=64, steps=150, epochs=20, lr=3e-3),
    "tcn": dict(batch=4, steps=80, epochs=16, lr=2e-3),
    "geoc": dict(batch=256, steps=100, epochs=12, lr=2e-2),
}
#: Targets per TCN training chunk (a multiple of the loss segment).
TCN_OUTPUTS = 750
#: Epochs without a better validation loss before stopping.
PATIENCE = 3
#: A validation loss is better only when it beats the best by this fraction of it: noise-level gains
#: do not keep training going.
MIN_IMPROVEMENT = 1e-3
#: The learning rate is multiplied by this after each epoch that did not improve the validation loss,
#: so a model on a plateau gets finer steps before `PATIENCE` stops it.
LR_FACTOR = 0.3
#: Validation batches (fixed, no augmentation).
VAL_BATCHES = 8


def normalization(task, segments):
    """Per-channel mean and standard deviation of inputs and outputs over the training segments. For a
    rotation-invariant task, x and y of each planar pair share mean 0 and one scale."""
    x = np.concatenate([s.inputs for s in segments]).astype(np.float64)
    y = np.concatenate([s.targets for s in segments]).astype(np.float64)
    stats = []
    for values, features in ((x, task.inputs), (y, task.outputs)):
        mean, std = values.mean(axis=0), values.std(axis=0)
        if task.rotation_invariant:
            for a, b in data.planar_pairs(features):
                scale = np.sqrt((values[:, a] ** 2 + values[:, b] ** 2).mean() / 2)
                mean[a] = mean[b] = 0.0
                std[a] = std[b] = scale
        stats += [mean, np.maximum(std, 1e-3)]
    return stats


class Sampler:
    """Random training batches (or fixed validation batches) from a list of segments."""

    def __init__(self, task, segments, window, seq_outputs, rng, augment):
        self.task, self.segments, self.window = task, segments, window
        self.seq_outputs = seq_outputs
        self.rng, self.augment = rng, augment
        self.in_pairs = data.planar_pairs(task.inputs)
        self.out_pairs = data.planar_pairs(task.outputs)
        span = seq_outputs if seq_outputs else spec.LOSS_SEGMENT
        # First row of a sample whose window is full, and how many such starts each segment has.
        self.first = window - 1
        self.starts = np.array([max(0, len(s.targets) - self.first - span + 1) for s in segments])
        if self.starts.sum() == 0:
            raise data.DatasetError("no segment is long enough for one training sample")
        self.weights = self.starts / self.starts.sum()
        self.span = span

    def _pick(self, n):
        seg = self.rng.choice(len(self.segments), size=n, p=self.weights)
        offs = (self.rng.random(n) * self.starts[seg]).astype(np.int64)
        return seg, offs + self.first

    def batch(self, n):
        """(x, y): for a window model x [n * S, W, C_in] and y [n, S, C_out]; for the TCN x
        [n, W - 1 + P, C_in] and y [n, P, C_out]."""
        seg, first = self._pick(n)
        # One chunk per sample: the rows from the first window's start to the last target's row.
        x = np.stack([self.segments[i].inputs[k - self.window + 1 : k + self.span] for i, k in zip(seg, first)])
        y = np.stack([self.segments[i].targets[k : k + self.span] for i, k in zip(seg, first)])
        if self.augment and self.task.rotation_invariant:
            angle = self.rng.uniform(-np.pi, np.pi, size=n)
            x = data.rotate(x, angle.reshape(n, 1), self.in_pairs)
            y = data.rotate(y, angle.reshape(n, 1), self.out_pairs)
        x, y = torch.from_numpy(x), torch.from_numpy(y)
        if not self.seq_outputs:
            # [n, W + S - 1, C] -> [n, S, C, W] -> [n * S, W, C]: the S consecutive windows.
            x = x.unfold(1, self.window, 1).permute(0, 1, 3, 2).reshape(-1, self.window, x.shape[2])
        return x.contiguous(), y


def position_loss(pred, y):
    """Mean squared position error over loss segments; pred and y [B, P, C] (normalised units)."""
    b, p, c = y.shape
    s = spec.LOSS_SEGMENT
    e = (pred - y).reshape(b, p // s, s, c)
    return e.cumsum(dim=2).pow(2).mean()


def _normalized_loss(model, arch, x, y):
    """The position loss of a model on one batch (see `Sampler.batch` for the shapes)."""
    b, p, c = y.shape
    if arch == "tcn":
        pred = model.core.sequence((x - model.in_mean) / model.in_std)[:, -p:, :]
    else:
        pred = model.normalized_forward(x).reshape(b, p, c)
    return position_loss(pred, (y - model.out_mean) / model.out_std)


def fit_gradient(model, arch, task, train, val, seed, schedule=None, progress=None):
    """Adam on the position loss. With `val`: the learning rate falls by `LR_FACTOR` after an epoch
    that did not improve the validation loss, and training stops `PATIENCE` epochs after the best one
    (or at the budget's cap). With `schedule` (learning rate per epoch) and no `val`: exactly those
    epochs, as a cross-validation fold ran them. With neither: the cap, the rate falling on the
    training loss. Returns the best model (the last without `val`), the epoch it came from (1-based)
    and the history (losses and rate per epoch)."""
    budget = BUDGET[arch]
    epochs = len(schedule) if schedule else budget["epochs"]
    window = 1 if arch == "geoc" else spec.window_of(arch)
    seq = TCN_OUTPUTS if arch == "tcn" else 0
    rng = np.random.default_rng(seed)
    torch.manual_seed(seed)
    sampler = Sampler(task, train, window, seq, rng, augment=True)
    val_batches = []
    if val:
        val_sampler = Sampler(task, val, window, seq, np.random.default_rng(seed + 1), augment=False)
        val_batches = [val_sampler.batch(budget["batch"]) for _ in range(VAL_BATCHES)]
    opt = torch.optim.Adam(model.parameters(), lr=budget["lr"])
    lr = budget["lr"]
    best, best_epoch, best_loss, history = None, 0, float("inf"), []
    bar = tqdm(range(1, epochs + 1), desc=progress or arch, leave=False, unit="epoch")
    for epoch in bar:
        if schedule:
            lr = schedule[epoch - 1]
        for group in opt.param_groups:
            group["lr"] = lr
        model.train()
        total = 0.0
        for _ in range(budget["steps"]):
            x, y = sampler.batch(budget["batch"])
            loss = _normalized_loss(model, arch, x, y)
            opt.zero_grad()
            loss.backward()
            torch.nn.utils.clip_grad_norm_(model.parameters(), 1.0)
            opt.step()
            total += float(loss.detach())
        train_loss = total / budget["steps"]
        model.eval()
        if val_batches:
            with torch.no_grad():
                val_loss = float(np.mean([float(_normalized_loss(model, arch, x, y)) for x, y in val_batches]))
        else:
            val_loss = train_loss
        history.append({"epoch": epoch, "lr": lr, "train_loss": train_loss, "val_loss": val_loss})
        bar.set_postfix(train=f"{train_loss:.4f}", val=f"{val_loss:.4f}", lr=f"{lr:.1e}")
        if schedule:
            best_epoch = epoch
            continue
        if val_loss < best_loss * (1.0 - MIN_IMPROVEMENT):
            best_epoch, best_loss = epoch, val_loss
            if val_batches:
                best = copy.deepcopy(model.state_dict())
        else:
            lr *= LR_FACTOR
            if val_batches and epoch - best_epoch >= PATIENCE:
                break
    if val_batches:
        if best is None:
            # Only a validation loss that is never finite (training diverged) leaves nothing to keep.
            raise RuntimeError(f"{arch}: no epoch of {epochs} gave a finite validation loss (last: {val_loss})")
        model.load_state_dict(best)
    model.eval()
    return model, best_epoch, history


def replay_schedule(history, best_epoch):
    """The learning rates a fold trained its best model with: the final model replays them."""
    return [h["lr"] for h in history[:best_epoch]]


def last_steps(task, segments, window):
    """Inputs of the last window step and the targets, for every full window (baseline fits)."""
    x = np.concatenate([s.inputs[window - 1 :] for s in segments])
    y = np.concatenate([s.targets[window - 1 :] for s in segments])
    return x, y


#: Windows per chunk of the ARX's normal equations.
ARX_CHUNK = 4096


def arx_chunks(segments, window):
    """(windows [n, W, C], next velocities [n, C_out]) in chunks, over every full window."""
    for s in segments:
        ends = np.arange(window - 1, len(s.targets))
        for a in range(0, len(ends), ARX_CHUNK):
            e = ends[a : a + ARX_CHUNK]
            yield data.windows(s, e, window), s.targets[e]


def fit(arch, task, train, val, seed, schedule=None, progress=None):
    """Fits one architecture on the training segments; returns (model in physical units, info)."""
    started = time.monotonic()
    info = {"arch": arch}
    if arch == "persistence":
        # v_{k+1} = v_k: fitted to nothing, exported so that the MPC can run it as an HMP.
        vel = task.velocity_inputs()
        model = baselines.Affine(vel, np.eye(len(vel)), np.zeros(len(vel)))
    elif arch == "linear":
        x, y = last_steps(task, train, spec.WINDOW)
        force = [i for i, f in enumerate(task.inputs) if f.name.startswith("force")]
        model = baselines.fit_affine(x, y, force)
    elif arch == "vdcm":
        x, y = last_steps(task, train, spec.WINDOW)
        chans = [i for i, f in enumerate(task.inputs) if f.name.startswith(("cmd", "force"))]
        model = baselines.fit_affine(x, y, chans)
    elif arch == "arx":
        model = baselines.fit_arx(arx_chunks(train, spec.WINDOW), task.rotation_invariant)
    elif arch == "geoc":
        model = baselines.GeoC()
        out_std = normalization(task, train)[3]
        scaled = _Scaled(model, out_std, len(task.inputs))
        _, best_epoch, history = fit_gradient(scaled, "geoc", task, train, val, seed, schedule, progress)
        info.update(best_epoch=best_epoch, history=history, parameters=model.readable())
    else:
        stats = normalization(task, train)
        core = nets.build(arch, task, spec.window_of(arch))
        model = nets.Normalized(core, *stats)
        model, best_epoch, history = fit_gradient(model, arch, task, train, val, seed, schedule, progress)
        info.update(best_epoch=best_epoch, history=history)
    info["train_s"] = time.monotonic() - started
    model.eval()
    return model, info


class _Scaled(torch.nn.Module):
    """A physical-unit model seen by the loss in normalised output units (divided by out_std)."""

    def __init__(self, inner, out_std, c_in):
        super().__init__()
        self.inner = inner
        self.register_buffer("in_mean", torch.zeros(c_in))
        self.register_buffer("in_std", torch.ones(c_in))
        self.register_buffer("out_mean", torch.zeros(len(out_std)))
        self.register_buffer("out_std", torch.as_tensor(out_std, dtype=torch.float32))

    def normalized_forward(self, x):
        return self.inner(x) / self.out_std
