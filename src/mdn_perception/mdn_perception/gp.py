"""Sparse Gaussian-process regression by the Subset of Regressors (SoR), as the paper.

The paper's GP (MATLAB-style, Methods "Gaussian Processes") is a Subset-of-Regressors
sparse GP: kernel type and length scale chosen in an outer Bayesian optimisation, signal
and noise levels fitted in an inner loop by a quasi-Newton optimiser. This module is that
model, ROS-free, on torch:

- The active set (the "regressors") is a seeded random subset of ``inducing_points``
  training taps.
- Covariance functions are gpytorch's (Matérn 1/2 = exponential, Matérn 3/2, Matérn 5/2,
  rational quadratic, squared exponential), isotropic, with the length scale held fixed
  during the inner fit; ``k = s² k̃`` with the signal variance ``s²`` fitted.
- The inner loop maximises SoR's exact log marginal likelihood
  ``log N(y | 0, s² K̃fu K̃uu⁻¹ K̃uf + σ² I)`` over ``(log s², log σ²)`` with L-BFGS
  (strong-Wolfe line search). The kernel matrices do not depend on ``s²`` or ``σ²``, so
  one eigendecomposition of ``Ṽ Ṽᵀ`` (``Ṽ = L̃⁻¹ K̃uf``, ``L̃ = chol K̃uu``) makes every
  likelihood evaluation O(m).
- Prediction uses SoR's equations (Quiñonero-Candela & Rasmussen 2005, eq. 16):
  ``mean = K*u (Kuf Kfu + σ² Kuu)⁻¹ Kuf y``, ``var_f = σ² K*u (Kuf Kfu + σ² Kuu)⁻¹ Ku*``,
  and the predictive std adds the noise: ``sqrt(var_f + σ²)``.

gpytorch's own sparse machinery (``InducingPointKernel``) is SGPR/VFE (Titsias 2009): its
training objective adds a trace term to this likelihood and its predictive variance uses
the exact prior ``K**`` (DTC-like, with a diagonal correction), so only its predictive mean
equals SoR's. Hence SoR's equations are written out here instead.

Inputs and targets are standardised inside the model (inputs: per-feature mean removed, one
common scale, the RMS of the centred displacements), so it takes raw displacements in pixels
and returns the quantity's units; the length scale is in standardised input units.
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, fields

import gpytorch
import numpy as np
import torch
from tqdm import tqdm

from .mixture import Mixture
from .trained import TrainedModel, register_kind

KERNELS = (
    'exponential',
    'matern32',
    'matern52',
    'rational_quadratic',
    'squared_exponential',
)
STATE_VERSION = 1
DEFAULT_INDUCING_POINTS = 2000
_STD_FLOOR = 1e-8
_NOISE_FLOOR = 1e-6
_JITTERS = (1e-8, 1e-6, 1e-4, 1e-2)
#: What ``SparseGP.fit`` reports to its ``progress`` callback, in order.
FIT_STAGES = ('kernels', 'factorised', 'inner fit', 'predictive')
_PREDICT_CHUNK = 2048


class GPError(ValueError):
    """A GP configuration, input or state is invalid."""


@dataclass(frozen=True)
class GPConfig:
    """What a sparse GP fit needs; ``kernel`` and ``lengthscale`` are the outer (BO) knobs.

    ``lengthscale`` is in standardised input units (inputs have unit mean variance per
    feature, so a typical distance between two taps is of order sqrt(2 * input_length)).
    ``rq_alpha`` is the rational-quadratic shape, held fixed. ``max_iter`` bounds the
    L-BFGS iterations of the inner fit of signal and noise levels.
    """

    kernel: str = 'squared_exponential'
    lengthscale: float = 20.0
    inducing_points: int = DEFAULT_INDUCING_POINTS
    rq_alpha: float = 1.0
    max_iter: int = 100
    seed: int = 0

    @classmethod
    def from_dict(cls, values: dict) -> GPConfig:
        """From a dict (e.g. an optimisation's JSON); unknown keys are an error."""
        unknown = sorted(set(values) - {f.name for f in fields(cls)})
        if unknown:
            raise GPError(f'GPConfig: unknown field(s) {", ".join(unknown)}')
        return cls(**values)

    def __post_init__(self):
        if self.kernel not in KERNELS:
            raise GPError(f'unknown kernel {self.kernel!r}; choose one of {", ".join(KERNELS)}')
        for name in ('lengthscale', 'rq_alpha'):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
                raise GPError(f'{name} must be a positive finite number, got {value!r}')
        for name in ('inducing_points', 'max_iter'):
            value = getattr(self, name)
            if not (isinstance(value, int) and value >= 1):
                raise GPError(f'{name} must be a positive integer, got {value!r}')


def make_kernel(kernel: str, lengthscale: float, rq_alpha: float = 1.0) -> gpytorch.kernels.Kernel:
    """An isotropic, unit-variance gpytorch kernel with its length scale (and RQ shape) fixed."""
    if kernel == 'exponential':
        k = gpytorch.kernels.MaternKernel(nu=0.5)
    elif kernel == 'matern32':
        k = gpytorch.kernels.MaternKernel(nu=1.5)
    elif kernel == 'matern52':
        k = gpytorch.kernels.MaternKernel(nu=2.5)
    elif kernel == 'rational_quadratic':
        k = gpytorch.kernels.RQKernel()
        k.alpha = rq_alpha
    elif kernel == 'squared_exponential':
        k = gpytorch.kernels.RBFKernel()
    else:
        raise GPError(f'unknown kernel {kernel!r}; choose one of {", ".join(KERNELS)}')
    k.lengthscale = lengthscale
    k = k.double()
    k.requires_grad_(False)
    return k


def _kernel_matrix(kernel: gpytorch.kernels.Kernel, x1: torch.Tensor, x2: torch.Tensor):
    with torch.no_grad(), gpytorch.settings.lazily_evaluate_kernels(False):
        return kernel(x1, x2).to_dense()


def _cholesky_with_jitter(matrix: torch.Tensor) -> tuple[torch.Tensor, float]:
    """Cholesky factor of a unit-diagonal kernel matrix, adding the least jitter that works."""
    eye = torch.eye(matrix.shape[0], dtype=matrix.dtype)
    for jitter in _JITTERS:
        factor, info = torch.linalg.cholesky_ex(matrix + jitter * eye)
        if int(info) == 0:
            return factor, jitter
    raise GPError(
        'the inducing-point kernel matrix is not positive definite even with jitter '
        f'{_JITTERS[-1]}; try a shorter length scale'
    )


def _as_inputs(x, input_length: int | None = None) -> torch.Tensor:
    array = np.asarray(x, dtype=np.float64)
    if array.ndim != 2:
        raise GPError(f'inputs must be 2-D (N, input_length), got shape {array.shape}')
    if input_length is not None and array.shape[1] != input_length:
        raise GPError(f'inputs have {array.shape[1]} columns; the model takes {input_length}')
    if not np.all(np.isfinite(array)):
        raise GPError('inputs contain NaN or inf')
    return torch.from_numpy(array)


class SparseGP:
    """A fitted SoR sparse GP (single output). Build with :meth:`fit` or :meth:`from_state`."""

    def __init__(self, config: GPConfig, tensors: dict[str, torch.Tensor], fitted: dict):
        self.config = config
        self._x_mean = tensors['x_mean']
        self._x_std = tensors['x_std']
        self._inducing = tensors['inducing']
        self._weights = tensors['weights']
        self._var_root = tensors['var_root']
        self.y_mean = float(fitted['y_mean'])
        self.y_std = float(fitted['y_std'])
        self.signal_variance = float(fitted['signal_variance'])
        self.noise_variance = float(fitted['noise_variance'])
        self.jitter = float(fitted['jitter'])
        self.log_marginal_likelihood = float(fitted['log_marginal_likelihood'])
        self.inner_steps = int(fitted.get('inner_steps', 0))
        self._kernel = make_kernel(config.kernel, config.lengthscale, config.rq_alpha)

    @property
    def input_length(self) -> int:
        return int(self._inducing.shape[1])

    @property
    def inducing_points(self) -> int:
        """The size of the active set actually used (at most the training-set size)."""
        return int(self._inducing.shape[0])

    @classmethod
    def fit(cls, config: GPConfig, x, y, progress=None) -> SparseGP:
        """Fit on raw inputs ``x`` (N, D) and targets ``y`` (N,).

        ``progress(stage, nll=None)`` is called at each of ``FIT_STAGES`` ('inner fit' once
        per likelihood evaluation, with the negative log marginal likelihood).
        """
        progress = progress or (lambda stage, nll=None: None)
        inputs = _as_inputs(x)
        targets = torch.from_numpy(np.asarray(y, dtype=np.float64).reshape(-1))
        n = inputs.shape[0]
        if targets.shape[0] != n:
            raise GPError(f'{n} inputs but {targets.shape[0]} targets')
        if n < 2:
            raise GPError('a GP needs at least two training points')
        if not torch.all(torch.isfinite(targets)):
            raise GPError('targets contain NaN or inf')

        # One scale for all features (they are all pixels): per-feature scaling would blow
        # up the noise of markers far from the contact (measured: worse, docs/mdn_perception.md).
        x_mean = inputs.mean(0)
        x_scale = max(float((inputs - x_mean).square().mean().sqrt()), _STD_FLOOR)
        x_std = torch.full_like(x_mean, x_scale)
        y_mean = float(targets.mean())
        y_std = max(float(targets.std()), _STD_FLOOR)
        xs = (inputs - x_mean) / x_std
        ys = (targets - y_mean) / y_std

        generator = torch.Generator().manual_seed(config.seed)
        m = min(config.inducing_points, n)
        inducing = xs[torch.randperm(n, generator=generator)[:m]].clone()

        kernel = make_kernel(config.kernel, config.lengthscale, config.rq_alpha)
        k_uu = _kernel_matrix(kernel, inducing, inducing)
        k_uf = _kernel_matrix(kernel, inducing, xs)
        progress('kernels')
        chol_uu, jitter = _cholesky_with_jitter(k_uu)
        v = torch.linalg.solve_triangular(chol_uu, k_uf, upper=False)
        del k_uf
        eigvals, eigvecs = torch.linalg.eigh(v @ v.T)
        eigvals = eigvals.clamp_min(0.0)
        proj = eigvecs.T @ (v @ ys)  # c = Uᵀ Ṽ y
        yy = float(ys @ ys)
        del v
        progress('factorised')

        def neg_log_ml(log_s2: torch.Tensor, log_n2: torch.Tensor) -> torch.Tensor:
            s2 = log_s2.exp()
            n2 = log_n2.exp() + _NOISE_FLOOR
            denom = s2 * eigvals + n2
            log_det = n * torch.log(n2) + torch.log1p(s2 * eigvals / n2).sum()
            quad = (yy - s2 * (proj.square() / denom).sum()) / n2
            return 0.5 * (log_det + quad + n * math.log(2 * math.pi))

        params = torch.tensor([0.0, math.log(0.1)], dtype=torch.float64, requires_grad=True)
        optimiser = torch.optim.LBFGS(
            [params],
            lr=1.0,
            max_iter=config.max_iter,
            tolerance_grad=1e-9,
            tolerance_change=1e-12,
            line_search_fn='strong_wolfe',
        )
        steps = [0]

        def closure():
            optimiser.zero_grad()
            loss = neg_log_ml(params[0], params[1])
            loss.backward()
            steps[0] += 1
            progress('inner fit', float(loss.detach()))
            return loss

        optimiser.step(closure)
        with torch.no_grad():
            nll = float(neg_log_ml(params[0], params[1]))
            if not math.isfinite(nll):
                raise GPError('the marginal likelihood is not finite after the inner fit')
            s2 = float(params[0].exp())
            n2 = float(params[1].exp()) + _NOISE_FLOOR
            denom = s2 * eigvals + n2
            # mean = k̃* a with a = L̃⁻ᵀ U diag(s²/(s²λ+σ²)) c;
            # var_f = σ² s² |B k̃*ᵀ|² with B = diag((s²λ+σ²)^-½) Uᵀ L̃⁻¹.
            weights = torch.linalg.solve_triangular(
                chol_uu.T, (eigvecs @ (s2 * proj / denom)).unsqueeze(1), upper=True
            ).squeeze(1)
            chol_inv = torch.linalg.solve_triangular(
                chol_uu, torch.eye(m, dtype=torch.float64), upper=False
            )
            var_root = (eigvecs.T @ chol_inv) / denom.sqrt().unsqueeze(1)
        tensors = {
            'x_mean': x_mean,
            'x_std': x_std,
            'inducing': inducing,
            'weights': weights,
            'var_root': var_root,
        }
        fitted = {
            'y_mean': y_mean,
            'y_std': y_std,
            'signal_variance': s2,
            'noise_variance': n2,
            'jitter': jitter,
            'log_marginal_likelihood': -nll,
            'inner_steps': steps[0],
        }
        progress('predictive')
        return cls(config, tensors, fitted)

    def predict(self, x) -> tuple[np.ndarray, np.ndarray]:
        """Predictive mean and std (noise included) in target units, each shape (N,)."""
        xs = (_as_inputs(x, self.input_length) - self._x_mean) / self._x_std
        means, stds = [], []
        for rows in torch.split(xs, _PREDICT_CHUNK):  # bounds memory to chunk x m
            k = _kernel_matrix(self._kernel, rows, self._inducing)
            reduced = self.signal_variance * (k @ self._var_root.T).square().sum(1)
            means.append(k @ self._weights)
            stds.append((self.noise_variance * (reduced + 1.0)).sqrt())  # var_f + σ²
        mean = torch.cat(means) if means else torch.zeros(0, dtype=torch.float64)
        std = torch.cat(stds) if stds else torch.zeros(0, dtype=torch.float64)
        return (mean * self.y_std + self.y_mean).numpy(), (std * self.y_std).numpy()

    def state(self) -> dict:
        """Tensors and plain values only, so ``torch.load(weights_only=True)`` reads it back."""
        return {
            'gp_state_version': STATE_VERSION,
            'config': asdict(self.config),
            'x_mean': self._x_mean,
            'x_std': self._x_std,
            'inducing': self._inducing,
            'weights': self._weights,
            'var_root': self._var_root,
            'y_mean': self.y_mean,
            'y_std': self.y_std,
            'signal_variance': self.signal_variance,
            'noise_variance': self.noise_variance,
            'jitter': self.jitter,
            'log_marginal_likelihood': self.log_marginal_likelihood,
        }

    @classmethod
    def from_state(cls, state: dict) -> SparseGP:
        """Rebuild from :meth:`state`; a missing, mis-shaped or foreign entry raises GPError."""
        if not isinstance(state, dict):
            raise GPError(f'GP state must be a dict, got {type(state).__name__}')
        version = state.get('gp_state_version')
        if version != STATE_VERSION:
            raise GPError(f'GP state version {version!r}; this code reads {STATE_VERSION}')
        try:
            config = GPConfig(**state['config'])
            tensors = {
                name: state[name].to(torch.float64)
                for name in ('x_mean', 'x_std', 'inducing', 'weights', 'var_root')
            }
            fitted = {
                name: float(state[name])
                for name in (
                    'y_mean',
                    'y_std',
                    'signal_variance',
                    'noise_variance',
                    'jitter',
                    'log_marginal_likelihood',
                )
            }
        except (KeyError, TypeError, AttributeError) as exc:
            raise GPError(f'GP state is incomplete or malformed: {exc!r}') from exc
        m, d = tensors['inducing'].shape
        expected = {
            'x_mean': (d,),
            'x_std': (d,),
            'weights': (m,),
            'var_root': (m, m),
        }
        for name, shape in expected.items():
            if tuple(tensors[name].shape) != shape:
                raise GPError(
                    f'GP state {name} has shape {tuple(tensors[name].shape)}, expected {shape}'
                )
        return cls(config, tensors, fitted)


class GPModel(TrainedModel):
    """The 'gp' kind: a SoR sparse GP of one quantity, predicting a one-component Mixture.

    The component's sigma is the predictive std including the fitted noise level.
    """

    def __init__(self, quantity: str, input_length: int, config: dict, gp: SparseGP):
        super().__init__(quantity, input_length, config)
        if gp.input_length != self.input_length:
            raise GPError(f'GP takes {gp.input_length} inputs, model says {self.input_length}')
        self.gp = gp

    def predict(self, x) -> Mixture:
        mean, std = self.gp.predict(self.check_input(x))
        return Mixture(np.ones((len(mean), 1)), mean[:, None], std[:, None])

    def state(self) -> dict:
        return {**self.metadata(), 'gp': self.gp.state()}

    @classmethod
    def from_state(cls, state: dict) -> GPModel:
        try:
            quantity, input_length, config = (
                state['quantity'],
                state['input_length'],
                state['config'],
            )
            gp_state = state['gp']
        except (KeyError, TypeError) as exc:
            raise GPError(f'GP model state is incomplete: {exc!r}') from exc
        return cls(quantity, input_length, config, SparseGP.from_state(gp_state))


register_kind('gp', GPModel)


def train_gp(config: GPConfig, x, y, quantity: str, progress: bool = True) -> tuple[GPModel, dict]:
    """Fit a GP model of ``quantity`` on ``x`` (N, L) pixels, ``y`` (N,) paper units.

    Returns the model and a history dict: ``seconds``, ``inner_steps``, ``inducing_points``,
    the fitted ``signal_variance`` and ``noise_variance`` (standardised units), ``jitter``
    and ``log_marginal_likelihood``.
    """
    started = time.perf_counter()
    bar = tqdm(total=len(FIT_STAGES), desc=f'gp {quantity}', disable=not progress)

    seen = set()

    def report(stage: str, nll: float | None = None):
        if stage not in seen:
            seen.add(stage)
            bar.update(1)
        bar.set_postfix_str(stage if nll is None else f'{stage}: -log ML {nll:.1f}')

    try:
        gp = SparseGP.fit(config, x, y, progress=report)
    finally:
        bar.close()
    model = GPModel(quantity, gp.input_length, {'kind': 'gp', **asdict(config)}, gp)
    history = {
        'seconds': time.perf_counter() - started,
        'inner_steps': gp.inner_steps,
        'inducing_points': gp.inducing_points,
        'signal_variance': gp.signal_variance,
        'noise_variance': gp.noise_variance,
        'jitter': gp.jitter,
        'log_marginal_likelihood': gp.log_marginal_likelihood,
    }
    return model, history
