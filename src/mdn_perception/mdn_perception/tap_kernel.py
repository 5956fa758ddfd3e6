"""One tap through a predictor's linear MDNs, in buffers allocated once (the node's case).

ROS-free, torch-free at call time. A tap arriving every 20 ms or more finds the
process's caches cold: each distinct numpy call and each temporary costs several
microseconds more than when warm, so the predictor's per-tap work is bounded by how many
calls it makes and how much memory it touches, not by the arithmetic. ``TapKernel``
does the whole answer in about 70 numpy calls writing into preallocated arrays:

- the folded float32 networks (``NeuralModel.folded``: batchnorm and the input
  standardisation in the dense layers) with the first layers of all models side by side
  in one matrix; every model's units are followed by a constant-1 unit, so a further
  layer's bias is the last row of its weight (no separate add), and the layers of one
  depth write one buffer that takes one ELU;
- the heads write one (Q, 3K) block whose means need only their centre added to be in SI
  units (the target scale and SI factor are folded into the head's weights; the centre is
  added in float64, where float32 would round a small mean near a large centre);
- the weights (softmax), sigmas (softplus + floor, times the target scale, calibration and
  SI factor), mode (the component maximising a_i / s_i), mean, std and entropy (Huber's
  first-order approximation, as ``Mixture.entropy``) of all Q quantities at once, into one
  (Q, 3K + 4) float64 block: weights | means | sigmas | mode, mean, std, entropy.

It takes MDNs of a linear target (no period) that share K; other kinds go through the
general path in ``predictor_core``, which this equals to float32 rounding.
"""

from __future__ import annotations

import numpy as np

from .data import QUANTITIES
from .neural import MDNModel
from .trained import ABSURD_OUTPUT_SCALES

_LOG_SQRT_2PI = 0.5 * np.log(2.0 * np.pi)
# The ufuncs' own reductions: np.sum, np.max and ndarray.all add Python wrappers per call.
_SUM, _MAX, _ALL = np.add.reduce, np.maximum.reduce, np.logical_and.reduce
#: Columns after the 3K weights, means and sigmas: the four summaries.
SUMMARIES = ('mode', 'mean', 'std', 'entropy')


def takes(models) -> bool:
    """Whether ``TapKernel`` can answer for all of ``models``: linear MDNs sharing K."""
    return (
        bool(models)
        and all(isinstance(m, MDNModel) and m.period is None for m in models)
        and len({int(m.config['components']) for m in models}) == 1
    )


def _elu(h: np.ndarray, scratch: np.ndarray) -> None:
    """ELU in place in three calls: max(h, expm1(min(h, 0))) (expm1(h) >= h for h <= 0)."""
    np.minimum(h, 0.0, out=scratch)
    np.expm1(scratch, out=scratch)
    np.maximum(h, scratch, out=h)


def _with_constant(weight: np.ndarray, bias: np.ndarray) -> np.ndarray:
    """(in + 1, out + 1): ``weight`` with ``bias`` as its last row and a constant-1 output."""
    augmented = np.zeros((weight.shape[0] + 1, weight.shape[1] + 1))
    augmented[:-1, :-1] = weight
    augmented[-1, :-1] = bias
    augmented[-1, -1] = 1.0
    return augmented


class TapKernel:
    """The linear MDNs of one predictor (``takes``) for one float32 tap at a time: one call
    at a time, as its buffers are its own (the node's single-threaded executor)."""

    def __init__(self, models: list[MDNModel]):
        if not takes(models):
            raise ValueError('TapKernel takes MDNs of a linear target that share K')
        self.names = [model.quantity for model in models]
        self.k = k = int(models[0].config['components'])
        folded = [model.folded() for model in models]
        q = len(models)
        depth = max(len(body) for body, _, _ in folded)
        # Each model's slice of each depth's buffer: its units and the constant 1 after them.
        widths = [[w.shape[1] + 1 for w, _ in body] for body, _, _ in folded]
        slices = [[None] * depth for _ in models]
        sizes = [0] * depth
        for i, model_widths in enumerate(widths):
            for d, width in enumerate(model_widths):
                slices[i][d] = slice(sizes[d], sizes[d] + width)
                sizes[d] += width
        self.hidden = [np.empty(size, np.float32) for size in sizes]
        self._scratch = [np.empty(size, np.float32) for size in sizes]
        first = np.zeros((folded[0][0][0][0].shape[0], sizes[0]))
        first_bias = np.zeros(sizes[0])
        for i, (body, _, _) in enumerate(folded):
            weight, bias = body[0]
            columns = slices[i][0]
            first[:, columns.start : columns.stop - 1] = weight
            first_bias[columns.start : columns.stop - 1] = bias
            first_bias[columns.stop - 1] = 1.0
        self.first = np.ascontiguousarray(first, dtype=np.float32)
        self.first_bias = first_bias.astype(np.float32)
        # Per depth after the first: (input view, weight, output view) of each model there.
        self.layers = [[] for _ in range(depth - 1)]
        self.z = np.empty((q, 3 * k), np.float32)
        self.heads = []
        for i, ((body, head_weight, head_bias), model) in enumerate(
            zip(folded, models, strict=True)
        ):
            for d, (weight, bias) in enumerate(body[1:], start=1):
                self.layers[d - 1].append(
                    (
                        self.hidden[d - 1][slices[i][d - 1]],
                        _with_constant(weight, bias).astype(np.float32),
                        self.hidden[d][slices[i][d]],
                    )
                )
            last = self.hidden[len(body) - 1][slices[i][len(body) - 1]]
            self.heads.append((last, self._head(model, head_weight, head_bias), self.z[i]))
        factors = np.array([QUANTITIES[name].si_scale for name in self.names])[:, None]
        y_scale = np.array([[m.norm.y_scale] for m in models])
        self.sigma_scale = y_scale * np.array([[m.sigma_scale] for m in models]) * factors
        self.sigma_floor = self.sigma_scale * np.array([[m.network.sigma_floor] for m in models])
        # Modes and means beyond these many SI units from these centres are absurd.
        self.centres = np.array([[m.norm.y_center] for m in models]) * factors
        self.limits = ABSURD_OUTPUT_SCALES * y_scale * factors
        self._allocate(q, k)

    def _head(self, model: MDNModel, weight: np.ndarray, bias: np.ndarray) -> np.ndarray:
        """(units + 1, 3K) float32: logits | means (SI, less the centre) | sigma
        pre-activations, with the bias as the last row."""
        k = self.k
        weight, bias = weight.astype(np.float64), bias.astype(np.float64)
        means, logits, sigmas = slice(0, k), slice(k, 2 * k), slice(2 * k, 3 * k)
        factor = QUANTITIES[model.quantity].si_scale
        scale = model.norm.y_scale * factor
        head = np.empty((weight.shape[0] + 1, 3 * k))
        head[:-1, :k], head[-1, :k] = weight[:, logits], bias[logits]
        head[:-1, k : 2 * k] = weight[:, means] * scale
        head[-1, k : 2 * k] = bias[means] * scale
        head[:-1, 2 * k :], head[-1, 2 * k :] = weight[:, sigmas], bias[sigmas]
        return head.astype(np.float32)

    def _allocate(self, q: int, k: int) -> None:
        self.block = block = np.empty((q, 3 * k + 4))
        self.weights, self.means = block[:, :k], block[:, k : 2 * k]
        self.sigmas, self.summary = block[:, 2 * k : 3 * k], block[:, 3 * k :]
        self._log_weights, self._log_sigmas = np.empty((q, k)), np.empty((q, k))
        self._a, self._b = np.empty((q, k)), np.empty((q, k))
        self._column, self._total = np.empty((q, 1)), np.empty((q, 1))
        self._pairs, self._pair_peak = np.empty((q, k, k)), np.empty((q, k, 1))
        self._best = np.empty(q, np.intp)
        # Flat index of row r's first mean in the block: the mode is block.flat[that + best].
        self._mean_starts = np.arange(q) * block.shape[1] + k
        self._flat = block.reshape(-1)
        self._far, self._sound = np.empty((q, 2)), np.empty((q, 2), bool)
        self._finite, self._finite_z = np.empty(block.shape, bool), np.empty(self.z.shape, bool)
        self._heads = block[:, : 3 * k]

    def __call__(self, x: np.ndarray) -> np.ndarray | None:
        """The (Q, 3K + 4) block for one float32 tap ``x`` (L,): weights | means | sigmas |
        mode, mean, std, entropy per quantity, in SI units; a view, overwritten next call.
        None when a head's output is not finite (nothing is summarised then)."""
        hidden = self.hidden[0]
        np.matmul(x, self.first, out=hidden)
        np.add(hidden, self.first_bias, out=hidden)
        _elu(hidden, self._scratch[0])
        for depth, layers in enumerate(self.layers, start=1):
            for inputs, weight, outputs in layers:
                np.matmul(inputs, weight, out=outputs)
            _elu(self.hidden[depth], self._scratch[depth])
        for inputs, weight, outputs in self.heads:
            np.matmul(inputs, weight, out=outputs)
        if not _ALL(np.isfinite(self.z, out=self._finite_z), axis=None):
            return None
        self._summarise()
        return self.block

    def _summarise(self) -> None:
        """Weights, sigmas and the four summaries of all rows from the heads in ``z``."""
        w, m, s, summary = self.weights, self.means, self.sigmas, self.summary
        log_w, log_s, a, b = self._log_weights, self._log_sigmas, self._a, self._b
        column, total = self._column, self._total
        self._heads[...] = self.z  # logits | means | sigma pre-activations
        np.add(m, self.centres, out=m)
        np.logaddexp(0.0, s, out=s)  # softplus, then + floor, times the SI scale
        np.multiply(s, self.sigma_scale, out=s)
        np.add(s, self.sigma_floor, out=s)
        np.log(s, out=log_s)
        _MAX(w, axis=1, keepdims=True, out=column)  # log-softmax and softmax
        np.subtract(w, column, out=log_w)
        np.exp(log_w, out=w)
        _SUM(w, axis=1, keepdims=True, out=total)
        np.divide(w, total, out=w)
        np.log(total, out=total)
        np.subtract(log_w, total, out=log_w)
        np.subtract(log_w, log_s, out=a)  # log(a_i / s_i): the mode's component
        a.argmax(axis=1, out=self._best)
        np.add(self._best, self._mean_starts, out=self._best)
        self._flat.take(self._best, out=summary[:, 0], mode='clip')
        np.multiply(w, m, out=b)  # mean
        _SUM(b, axis=1, out=summary[:, 1])
        np.subtract(m, summary[:, 1:2], out=b)  # variance: within + between components
        np.square(b, out=b)
        np.square(s, out=log_s)  # free now: ``a`` holds log(a_i / s_i)
        np.add(b, log_s, out=b)
        np.multiply(b, w, out=b)
        _SUM(b, axis=1, out=summary[:, 2])
        np.sqrt(summary[:, 2], out=summary[:, 2])
        # Entropy: -sum_i a_i log sum_j a_j N(m_i; m_j, s_j), log-sum-exp over j.
        pairs, peak = self._pairs, self._pair_peak
        np.subtract(m[:, :, None], m[:, None, :], out=pairs)
        np.divide(pairs, s[:, None, :], out=pairs)
        np.square(pairs, out=pairs)
        np.multiply(pairs, -0.5, out=pairs)
        np.subtract(a, _LOG_SQRT_2PI, out=a)  # log a_j - log s_j - log sqrt(2 pi)
        np.add(pairs, a[:, None, :], out=pairs)
        _MAX(pairs, axis=2, keepdims=True, out=peak)
        np.subtract(pairs, peak, out=pairs)
        np.exp(pairs, out=pairs)
        _SUM(pairs, axis=2, out=b)
        np.log(b, out=b)
        np.add(b, peak[:, :, 0], out=b)
        np.multiply(b, w, out=b)
        _SUM(b, axis=1, out=summary[:, 3])
        np.negative(summary[:, 3], out=summary[:, 3])

    def sound(self) -> bool:
        """Whether the last block is finite and its modes and means are not absurd (within
        ABSURD_OUTPUT_SCALES training stds of the training mean); if not, or if the call
        gave None, the general path says which check fails."""
        if not _ALL(np.isfinite(self.block, out=self._finite), axis=None):
            return False
        np.subtract(self.summary[:, :2], self.centres, out=self._far)
        np.abs(self._far, out=self._far)
        return bool(_ALL(np.less_equal(self._far, self.limits, out=self._sound), axis=None))
