"""S5-style diagonal MIMO state-space model: pure maths plus thin ``flax.linen`` modules.

This is the sequence model inside R2I's S3M world model (paper §3.1 "Architecture details";
Appendix B: diagonal state matrix, MIMO layers; Appendix C: resettable parallel scan).

One layer unrolls the discretised linear system (paper §2.1, eq. 2)::

    x_t = Λ̄ ⊙ x_{t-1} + B̄ u_t,        y_t = Re(C̃ x_t) + D ⊙ u_t

with a complex diagonal Λ (HiPPO-N init), complex B̃ (P, H), C̃ (H, P) and real D (H,).

Episode boundaries. ``is_first[t]`` means step ``t`` opens a new episode: the state it continues
from is replaced by ``x_init`` (the learned or zero initial state), i.e.
``x_t = Λ̄ ⊙ x_init + B̄ u_t``. Unlike ``fast_scan`` in R2I's ``ssm/common.py`` this is aligned
with the flag of the same step (no one-step-early reset) and uses an exactly associative
operator even when ``x_init != 0`` (R2I's ``init`` operator is associative only at 0).

Three modes, identical maths, shared parameters:

* ``"parallel"``: :func:`resettable_scan` (``jax.lax.associative_scan``), used in training.
* ``"sequential"``: :func:`sequential_scan` (``jax.lax.scan``), the reference and benchmark.
* ``"step"``: :func:`scan_step`, one step, used when acting and imagining.

Conventions: P = complex state size per layer, H = model width, L = layers, J = HiPPO blocks.
Everything runs in float32 / complex64; arbitrary leading batch dims ``...`` are supported.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from typing import Any, Literal

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np

__all__ = [
    "S5SSM",
    "SSMLayer",
    "SSMStack",
    "complex_to_features",
    "discretize",
    "hippo_n_init",
    "resettable_scan",
    "scan_operator",
    "scan_step",
    "sequential_scan",
]

Mode = Literal["auto", "parallel", "sequential", "step"]
Discretization = Literal["bilinear", "zoh"]
_MODES = ("auto", "parallel", "sequential", "step")

# The SSM's two projections, B̄u and C̃x, run in full float32 on every backend: on recent NVIDIA
# GPUs XLA's default float32 matmul is TF32 (a 10-bit mantissa), and B̄u feeds a recurrence of
# up to 1024 steps. The MLPs, heads and GLU keep the backend's default (TF32 allowed), as
# DreamerV3 and R2I train them in reduced precision anyway. On a CPU both are plain float32.
SSM_PRECISION = jax.lax.Precision.HIGHEST


# --------------------------------------------------------------------------------------------
# Initialisation (HiPPO-N, block-diagonal) -- Appendix B; official ``ssm/mimo.py``
# --------------------------------------------------------------------------------------------


@functools.lru_cache(maxsize=32)
def _hippo_n_numpy(block_size: int) -> tuple[np.ndarray, np.ndarray]:
    """Eigen-decomposition of the normal part of HiPPO-LegS, in float64.

    Returns ``Lambda: complex128 (N,)`` and ``V: complex128 (N, N)`` with
    ``S = V diag(Lambda) V^H`` and V unitary.
    """
    n = np.arange(block_size, dtype=np.float64)
    q = np.sqrt(2.0 * n + 1.0)
    # HiPPO-LegS: A_nk = -q_n q_k (n > k), A_nn = -(n + 1), zero above the diagonal.
    hippo = -np.tril(np.outer(q, q), k=-1) - np.diag(n + 1.0)
    p = np.sqrt(n + 0.5)
    normal = hippo + np.outer(p, p)  # S = A + p p^T = -1/2 I + skew-symmetric
    diag_mean = float(np.mean(np.diag(normal)))  # = -0.5
    skew = normal - np.diag(np.diag(normal))
    # -i * skew is Hermitian: real eigenvalues w, unitary eigenvectors; skew = V diag(i w) V^H.
    w, v = np.linalg.eigh(-1j * skew)
    lam = diag_mean + 1j * w
    lam.setflags(write=False)
    v.setflags(write=False)
    return lam, v


def hippo_n_init(block_size: int, n_blocks: int) -> tuple[jax.Array, jax.Array, jax.Array]:
    """HiPPO-N diagonal init tiled over ``n_blocks`` blocks (S5 block-diagonal init).

    Builds HiPPO-LegS A (size ``block_size``), its normal part S = A + p pᵀ with p_n = √(n+½)
    and Λ = mean(diag S) + i·eig(−i·(S − diag S)); every real part is −0.5. Computed in numpy
    float64, returned as complex64.

    Returns:
        Lambda: complex64 (P,) with P = block_size * n_blocks (same Λ tiled J times).
        V: complex64 (P, P), block-diagonal eigenvectors blockdiag(V_b, ..., V_b).
        Vinv: complex64 (P, P), blockdiag(V_bᴴ, ..., V_bᴴ) (= V⁻¹ since V_b is unitary).
    """
    if block_size < 1 or n_blocks < 1:
        raise ValueError(f"block_size and n_blocks must be >= 1, got {block_size}, {n_blocks}")
    lam, v = _hippo_n_numpy(int(block_size))
    eye = np.eye(n_blocks)
    lam_full = np.tile(lam, n_blocks)
    v_full = np.kron(eye, v)
    vinv_full = np.kron(eye, v.conj().T)
    return (
        jnp.asarray(lam_full, jnp.complex64),
        jnp.asarray(v_full, jnp.complex64),
        jnp.asarray(vinv_full, jnp.complex64),
    )


# --------------------------------------------------------------------------------------------
# Discretisation -- paper §2.1 eq. (2); official ``ssm/mimo.py``
# --------------------------------------------------------------------------------------------


def discretize(
    Lambda: jax.Array,
    B_tilde: jax.Array,
    delta: jax.Array,
    method: Discretization = "bilinear",
) -> tuple[jax.Array, jax.Array]:
    """Discretise the diagonal continuous system with per-state step sizes.

    Args:
        Lambda: complex64 (..., P) continuous eigenvalues.
        B_tilde: complex64 (..., P, H) continuous input matrix (in the eigenbasis).
        delta: float32 (..., P) step sizes Δ (> 0).
        method: ``"bilinear"`` (R2I default): Λ̄ = (1 + Δ/2·Λ)/(1 − Δ/2·Λ),
            B̄ = Δ/(1 − Δ/2·Λ) ⊙ B̃; or ``"zoh"``: Λ̄ = exp(ΔΛ), B̄ = (Λ̄ − 1)/Λ ⊙ B̃.

    Returns:
        Lambda_bar: complex64 (..., P); B_bar: complex64 (..., P, H).
    """
    Lambda = jnp.asarray(Lambda)
    delta = jnp.asarray(delta).astype(jnp.real(Lambda).dtype)
    if method == "bilinear":
        inv = 1.0 / (1.0 - 0.5 * delta * Lambda)
        Lambda_bar = inv * (1.0 + 0.5 * delta * Lambda)
        scale = inv * delta
    elif method == "zoh":
        Lambda_bar = jnp.exp(delta * Lambda)
        scale = (Lambda_bar - 1.0) / Lambda
    else:
        raise ValueError(f"unknown discretization {method!r}; expected 'bilinear' or 'zoh'")
    return Lambda_bar, scale[..., None] * B_tilde


# --------------------------------------------------------------------------------------------
# Resettable scan -- Appendix C; official ``ssm/common.py``
# --------------------------------------------------------------------------------------------


def scan_operator(
    e_i: tuple[jax.Array, jax.Array], e_j: tuple[jax.Array, jax.Array]
) -> tuple[jax.Array, jax.Array]:
    """Plain first-order linear-recurrence operator, exactly associative.

    An element (a, b) stands for the affine map x ↦ a·x + b; ``e_i ∘ e_j`` applies e_i first:
    (a_i, b_i) ∘ (a_j, b_j) = (a_j·a_i, a_j·b_i + b_j). Resets are folded into the leaves by
    :func:`resettable_scan`, so no done flag is needed here (paper Appendix C, reformulated).
    """
    a_i, b_i = e_i
    a_j, b_j = e_j
    return a_j * a_i, a_j * b_i + b_j


def _broadcast_scan_inputs(
    a: jax.Array, bu: jax.Array, is_first: jax.Array, x0: jax.Array, x_init: jax.Array
) -> tuple[tuple[int, ...], jnp.dtype]:
    """Common batch shape ``(...)`` and dtype of the scan inputs (validates shapes)."""
    if bu.ndim < 2:
        raise ValueError(f"bu must be (..., T, P), got shape {bu.shape}")
    T, P = bu.shape[-2:]
    if is_first.ndim < 1 or is_first.shape[-1] != T:
        raise ValueError(f"is_first must be (..., T={T}), got shape {is_first.shape}")
    for name, arr in (("a", a), ("x0", x0), ("x_init", x_init)):
        if arr.ndim < 1 or arr.shape[-1] != P:
            raise ValueError(f"{name} must end in P={P}, got shape {arr.shape}")
    a_batch: tuple[int, ...] = ()
    if a.ndim > 1:
        if a.shape[-2] != T:
            raise ValueError(f"a must be (P,) or (..., T={T}, P={P}), got shape {a.shape}")
        a_batch = a.shape[:-2]
    batch = jnp.broadcast_shapes(
        bu.shape[:-2], is_first.shape[:-1], x0.shape[:-1], x_init.shape[:-1], a_batch
    )
    dtype = jnp.result_type(a, bu, x0, x_init)
    return tuple(batch), dtype


def resettable_scan(
    a: jax.Array, bu: jax.Array, is_first: jax.Array, x0: jax.Array, x_init: jax.Array
) -> jax.Array:
    """Resettable linear recurrence via ``jax.lax.associative_scan`` (paper Appendix C).

    Computes x_t = a_t · x̃_{t−1} + bu_t with x̃_{t−1} = x_init where ``is_first[t]`` else
    x_{t−1}, and x_{−1} = x0. Resets are folded into the leaves,
    a'_t = (1 − d_t)·a_t and b'_t = bu_t + d_t·a_t·x_init, and x0 into the first leaf,
    b'_0 += a'_0·x0; then the plain :func:`scan_operator` is scanned. This is exactly
    associative for any x_init (unlike R2I's ``init`` operator in ``ssm/common.py``) and
    aligns a reset with the flag of its own step (pitfall 1). Differentiation (forward and
    reverse mode) goes through an exact custom JVP that is itself a linear scan.

    Args:
        a: complex64 (P,) or (..., T, P) per-step decay Λ̄.
        bu: complex64 (..., T, P) inputs B̄u_t.
        is_first: bool (..., T) episode-start flags.
        x0: complex64 (..., P) state before step 0.
        x_init: complex64 (P,) or (..., P) state an episode starts from.

    Returns:
        xs: complex64 (..., T, P), the state after every step.
    """
    a, bu, x0, x_init = map(jnp.asarray, (a, bu, x0, x_init))
    is_first = jnp.asarray(is_first)
    batch, dtype = _broadcast_scan_inputs(a, bu, is_first, x0, x_init)
    T, P = bu.shape[-2:]
    real_dtype = jnp.real(jnp.zeros((), dtype)).dtype
    d = jnp.broadcast_to(is_first.astype(bool), (*batch, T)).astype(real_dtype)[..., None]
    a_full = jnp.broadcast_to(a.astype(dtype), (*batch, T, P))
    bu = jnp.broadcast_to(bu.astype(dtype), (*batch, T, P))
    x0 = jnp.broadcast_to(x0.astype(dtype), (*batch, P))
    x_init = x_init.astype(dtype)[..., None, :]  # (P,) -> (1, P); (..., P) -> (..., 1, P)

    a_leaf = (1.0 - d) * a_full
    b_leaf = bu + d * a_full * x_init
    b_leaf = b_leaf.at[..., 0, :].add(a_leaf[..., 0, :] * x0)
    return _linear_scan(a_leaf, b_leaf, len(batch))


def _shift_right(x: jax.Array, axis: int) -> jax.Array:
    """x_{t-1} along ``axis`` with a zero at t = 0."""
    T = x.shape[axis]
    first = jnp.zeros_like(jax.lax.slice_in_dim(x, 0, 1, axis=axis))
    return jnp.concatenate([first, jax.lax.slice_in_dim(x, 0, T - 1, axis=axis)], axis=axis)


@functools.partial(jax.custom_jvp, nondiff_argnums=(2,))
def _linear_scan(a: jax.Array, b: jax.Array, axis: int) -> jax.Array:
    """x_t = a_t·x_{t−1} + b_t with x_{−1} = 0 (a_0 is unused), by ``associative_scan``."""
    _, xs = jax.lax.associative_scan(scan_operator, (a, b), axis=axis)
    return xs


@_linear_scan.defjvp
def _linear_scan_jvp(axis: int, primals: tuple, tangents: tuple) -> tuple[jax.Array, jax.Array]:
    # The tangent of a linear recurrence is the same recurrence driven by δa_t·x_{t−1} + δb_t.
    # Writing it out (instead of differentiating through the scan tree) is exact and roughly
    # halves XLA compile time of the backward pass; reverse mode transposes this linear scan.
    a, b = primals
    da, db = tangents
    xs = _linear_scan(a, b, axis)
    return xs, _linear_scan(a, da * _shift_right(xs, axis) + db, axis)


def scan_step(
    a: jax.Array, bu_t: jax.Array, is_first_t: jax.Array, x_prev: jax.Array, x_init: jax.Array
) -> jax.Array:
    """One step of the resettable recurrence (acting / imagination mode).

    Args:
        a: complex64 (P,) or (..., P) decay Λ̄.
        bu_t: complex64 (..., P) input B̄u_t.
        is_first_t: bool (...) episode-start flag of this step.
        x_prev: complex64 (..., P) previous state x_{t−1}.
        x_init: complex64 (P,) or (..., P) episode initial state.

    Returns:
        x_t: complex64 (..., P) = a · (x_init if is_first_t else x_prev) + bu_t.
    """
    is_first_t = jnp.asarray(is_first_t).astype(bool)[..., None]
    return a * jnp.where(is_first_t, x_init, x_prev) + bu_t


def sequential_scan(
    a: jax.Array, bu: jax.Array, is_first: jax.Array, x0: jax.Array, x_init: jax.Array
) -> jax.Array:
    """Same contract as :func:`resettable_scan`, computed step by step with ``jax.lax.scan``.

    The sequential reference mode (and the baseline for benchmarks); shapes as in
    :func:`resettable_scan`. Returns xs: complex64 (..., T, P).
    """
    a, bu, x0, x_init = map(jnp.asarray, (a, bu, x0, x_init))
    is_first = jnp.asarray(is_first)
    batch, dtype = _broadcast_scan_inputs(a, bu, is_first, x0, x_init)
    T, P = bu.shape[-2:]
    axis = len(batch)
    bu_seq = jnp.moveaxis(jnp.broadcast_to(bu.astype(dtype), (*batch, T, P)), axis, 0)
    d_seq = jnp.moveaxis(jnp.broadcast_to(is_first.astype(bool), (*batch, T)), axis, 0)
    x0 = jnp.broadcast_to(x0.astype(dtype), (*batch, P))
    x_init = x_init.astype(dtype)
    a = a.astype(dtype)
    a_seq = None if a.ndim == 1 else jnp.moveaxis(jnp.broadcast_to(a, (*batch, T, P)), axis, 0)

    def body(x_prev: jax.Array, inp: tuple) -> tuple[jax.Array, jax.Array]:
        a_t, bu_t, d_t = inp
        x_t = scan_step(a if a_t is None else a_t, bu_t, d_t, x_prev, x_init)
        return x_t, x_t

    _, xs = jax.lax.scan(body, x0, (a_seq, bu_seq, d_seq))
    return jnp.moveaxis(xs, 0, axis)


def complex_to_features(x: jax.Array) -> jax.Array:
    """Complex SSM states to real policy/critic features (paper §3.1, "policy inputs").

    Args:
        x: complex64 (..., L, P).

    Returns:
        float32 (..., L*P*2), layout layer-major, then state, then [Re, Im] interleaved.
    """
    x = jnp.asarray(x)
    if x.ndim < 2:
        raise ValueError(f"expected (..., L, P), got shape {x.shape}")
    feats = jnp.stack([jnp.real(x), jnp.imag(x)], axis=-1)
    return feats.reshape(*x.shape[:-2], -1)


KERNELS = "kernels"  # the flax collection of the step kernels (Agent.acting_params)
KERNEL_NAMES = ("Lambda_bar", "w_in", "w_out")


def step_kernels(
    lam_re: jax.Array,
    lam_im: jax.Array,
    B: jax.Array,
    C: jax.Array,
    log_step: jax.Array,
    method: Discretization = "bilinear",
    clip_eigs: bool = False,
) -> tuple[jax.Array, jax.Array, jax.Array]:
    """An S5 layer's parameters -> what its recurrence uses (paper Appendix B).

    Returns Λ̄ complex64 (P,); ``w_in`` float32 (H, 2P) = [Re B̄ᵀ | Im B̄ᵀ], so that B̄u is one
    real matmul; ``w_out`` float32 (2P, H) = [Re C̃ᵀ ; −Im C̃ᵀ], so that Re(C̃x) =
    [Re x | Im x] @ w_out. They depend on the parameters alone: acting computes them once per
    parameter update (the ``"kernels"`` collection) instead of at every env step.
    """
    if clip_eigs:
        lam_re = jnp.minimum(lam_re, -1e-4)
    Lambda = jax.lax.complex(lam_re, lam_im)
    B_tilde = jax.lax.complex(B[..., 0], B[..., 1])
    Lambda_bar, B_bar = discretize(Lambda, B_tilde, jnp.exp(log_step), method)
    w_in = jnp.concatenate([B_bar.real.T, B_bar.imag.T], axis=1)
    w_out = jnp.concatenate([C[..., 0].T, -C[..., 1].T], axis=0)
    return Lambda_bar, w_in, w_out


# --------------------------------------------------------------------------------------------
# flax.linen modules -- paper §3.1, Appendix B; official ``ssm/mimo.py``, ``ssm_nets.py``
# --------------------------------------------------------------------------------------------


def _check_mode(mode: str) -> None:
    if mode not in _MODES:
        raise ValueError(f"mode must be one of {_MODES}, got {mode!r}")


def resolve_scan(mode: str) -> str:
    """``"auto"`` -> the faster training scan on this backend; other modes pass through.

    GPU/TPU: ``"parallel"``, the resettable associative scan (paper Appendix C). CPU:
    ``"sequential"``, the same recurrence by ``lax.scan``: with one or two cores there is no
    parallelism for the associative scan's extra work (about 2T combines) to buy. Measured
    side by side (``benchmarks/results/speed``): the world-model step takes 0.81x the parallel
    scan's time at width 256, 4 x 1024 (train step 12.5 s against 13.2 s) and 0.83-0.89x at the
    cpu preset's windows; the train step compiles faster too (``benchmarks/results/
    compile_time``). Both are exact; tests check them against each other and a float64 loop.
    """
    if mode != "auto":
        return mode
    return "sequential" if jax.default_backend() == "cpu" else "parallel"


class _SSMModule(nn.Module):
    """The settings the three SSM modules share (state size P, HiPPO blocks J, the Δ range,
    discretisation, C init, eigenvalue clip), the ``step`` shorthand, and the kwargs that hand
    them to a submodule."""

    state_size: int
    n_blocks: int = 8
    dt_min: float = 1e-3
    dt_max: float = 1e-1
    discretization: Discretization = "bilinear"
    c_init: Literal["s5", "r2i"] = "s5"
    clip_eigs: bool = False

    def step(
        self,
        u: jax.Array,
        is_first: jax.Array | None,
        x_prev: jax.Array,
        x_init: jax.Array | None = None,
    ) -> tuple[jax.Array, jax.Array]:
        """One-step mode: ``u (..., H), is_first (...), x_prev -> (y (..., H), x)``."""
        return self(u, is_first, x_prev, x_init, mode="step")

    def _ssm_kwargs(self) -> dict[str, Any]:
        return {name: getattr(self, name) for name in _SSM_SETTINGS}


_SSM_SETTINGS = ("state_size", "n_blocks", "dt_min", "dt_max", "discretization", "c_init",
                 "clip_eigs")  # fmt: skip


class S5SSM(_SSMModule):
    """One S5 (MIMO, diagonal) SSM layer with resettable state (paper §3.1, Appendix B).

    Parameters (all float32):
        ``Lambda_re``, ``Lambda_im``: (P,) real / imaginary part of Λ (HiPPO-N, re = −0.5).
            With ``clip_eigs`` the forward pass uses min(Re Λ, −1e-4) (S5's ``clip_eigs``), so
            |Λ̄| < 1 and a long scan cannot blow up; off in R2I (``clip_eigs: False``).
        ``B``: (P, H, 2) [Re, Im] of B̃ = V⁻¹·B₀, B₀ real lecun_normal (fan_in P).
        ``C``: (H, P, 2) [Re, Im] of C̃ = C₀·V, with C₀ re/im each ~ N(0, 1/P) (S5 scale,
            ``c_init="s5"``, default) or ~ N(0, 1/(P·H)) (R2I's √H-smaller scale,
            ``c_init="r2i"``, official ``ssm/mimo.py``).
        ``D``: (H,) ~ N(0, 1).
        ``log_step``: (P,) ~ U[log dt_min, log dt_max]; Δ = exp(log_step) per state.

    Call ``module(u, is_first, x, x_init, mode=...)``:
        * ``mode="parallel"`` (default) / ``"sequential"`` / ``"auto"`` (the faster of the two
          here, :func:`resolve_scan`): ``u: float32 (..., T, H)``,
          ``is_first: bool (..., T)``, ``x = x0: complex64 (..., P)``,
          ``x_init: complex64 (P,) or (..., P)``;
          returns ``(y: float32 (..., T, H), xs: complex64 (..., T, P))``.
        * ``mode="step"``: ``u: (..., H)``, ``is_first: (...)``, ``x = x_prev: (..., P)``;
          returns ``(y: float32 (..., H), x: complex64 (..., P))``.
    ``is_first``, ``x`` and ``x_init`` default to "no resets" and zeros. All modes share the
    same parameters; :meth:`step` is a shorthand for ``mode="step"``. In step mode the layer
    reads Λ̄, ``w_in`` and ``w_out`` (:func:`step_kernels`) from the ``"kernels"`` collection
    when it holds them, and stores them there when the collection is mutable (never at
    ``init``: the parameters hold no kernels).
    """

    @nn.compact
    def __call__(
        self,
        u: jax.Array,
        is_first: jax.Array | None = None,
        x: jax.Array | None = None,
        x_init: jax.Array | None = None,
        mode: Mode = "parallel",
    ) -> tuple[jax.Array, jax.Array]:
        _check_mode(mode)
        mode = resolve_scan(mode)
        P, J = self.state_size, self.n_blocks
        if P % J != 0:
            raise ValueError(f"state_size {P} must be divisible by n_blocks {J}")
        block = P // J
        H = u.shape[-1]
        u = u.astype(jnp.promote_types(u.dtype, jnp.float32))

        def lambda_init(part: str):
            def init(key: jax.Array, shape: Sequence[int], dtype=jnp.float32) -> jax.Array:
                lam = hippo_n_init(block, J)[0]
                return (lam.real if part == "re" else lam.imag).astype(dtype)

            return init

        def b_init(key: jax.Array, shape: Sequence[int], dtype=jnp.float32) -> jax.Array:
            _, _, vinv = hippo_n_init(block, J)
            b0 = nn.initializers.lecun_normal()(key, (P, H), jnp.float32)  # fan_in = P
            b = vinv @ b0.astype(jnp.complex64)
            return jnp.stack([b.real, b.imag], axis=-1).astype(dtype)

        def c_init(key: jax.Array, shape: Sequence[int], dtype=jnp.float32) -> jax.Array:
            _, v, _ = hippo_n_init(block, J)
            std = 1.0 / np.sqrt(P) if self.c_init == "s5" else 1.0 / np.sqrt(P * H)
            c0 = std * jax.random.normal(key, (H, P, 2), jnp.float32)
            c = jax.lax.complex(c0[..., 0], c0[..., 1]) @ v
            return jnp.stack([c.real, c.imag], axis=-1).astype(dtype)

        def log_step_init(key: jax.Array, shape: Sequence[int], dtype=jnp.float32) -> jax.Array:
            lo, hi = np.log(self.dt_min), np.log(self.dt_max)
            return jax.random.uniform(key, shape, dtype, minval=lo, maxval=hi)

        lam_re = self.param("Lambda_re", lambda_init("re"), (P,))
        lam_im = self.param("Lambda_im", lambda_init("im"), (P,))
        B = self.param("B", b_init, (P, H, 2))
        C = self.param("C", c_init, (H, P, 2))
        D = self.param("D", nn.initializers.normal(stddev=1.0), (H,))
        log_step = self.param("log_step", log_step_init, (P,))

        stored = mode == "step" and self.has_variable(KERNELS, "w_in")
        if stored:  # precomputed once per parameter update (Agent.acting_params)
            Lambda_bar, w_in, w_out = (self.get_variable(KERNELS, n) for n in KERNEL_NAMES)
        else:
            Lambda_bar, w_in, w_out = step_kernels(
                lam_re, lam_im, B, C, log_step, self.discretization, self.clip_eigs
            )
            if (
                mode == "step"
                and self.is_mutable_collection(KERNELS)
                and not self.is_initializing()
            ):
                for name, value in zip(KERNEL_NAMES, (Lambda_bar, w_in, w_out)):
                    self.put_variable(KERNELS, name, value)

        bu_ri = jnp.matmul(u, w_in.astype(u.dtype), precision=SSM_PRECISION)
        bu = jax.lax.complex(bu_ri[..., :P], bu_ri[..., P:])

        seq_shape = u.shape[:-1]  # (..., T) or (...) in step mode
        batch = seq_shape if mode == "step" else seq_shape[:-1]
        if is_first is None:
            is_first = jnp.zeros(seq_shape, bool)
        if x is None:
            x = jnp.zeros((*batch, P), jnp.complex64)
        if x_init is None:
            x_init = jnp.zeros((P,), jnp.complex64)

        if mode == "step":
            xs = scan_step(Lambda_bar, bu, is_first, x, x_init)
        elif mode == "parallel":
            xs = resettable_scan(Lambda_bar, bu, is_first, x, x_init)
        else:
            xs = sequential_scan(Lambda_bar, bu, is_first, x, x_init)

        x_ri = jnp.concatenate([xs.real, xs.imag], axis=-1).astype(u.dtype)
        y = jnp.matmul(x_ri, w_out.astype(u.dtype), precision=SSM_PRECISION) + D * u
        return y, xs


class SSMLayer(_SSMModule):
    """S5 SSM → GeLU → GLU → residual → post-LayerNorm (paper §3.1; official ``ssm_nets.py``).

    out = LayerNorm(u + Dense_H(g) ⊙ σ(Dense'_H(g))), g = gelu(S5(u)); flax default tanh
    GeLU, LayerNorm eps 1e-6. Same call signature and modes as :class:`S5SSM`; returns
    ``(out: float32 like u, states: complex64 (..., T, P) or (..., P) in step mode)``.
    """

    @nn.compact
    def __call__(
        self,
        u: jax.Array,
        is_first: jax.Array | None = None,
        x: jax.Array | None = None,
        x_init: jax.Array | None = None,
        mode: Mode = "parallel",
    ) -> tuple[jax.Array, jax.Array]:
        H = u.shape[-1]
        v, xs = S5SSM(**self._ssm_kwargs(), name="ssm")(u, is_first, x, x_init, mode)
        g = nn.gelu(v)
        g = nn.Dense(H, name="glu_value")(g) * jax.nn.sigmoid(nn.Dense(H, name="glu_gate")(g))
        out = nn.LayerNorm(epsilon=1e-6, name="norm")(u + g)
        return out, xs


class SSMStack(_SSMModule):
    """L stacked :class:`SSMLayer` s: the S3M sequence model f_θ (paper §3.1; ``ssm_nets.py``).

    Call ``module(u, is_first, x, x_init, mode=...)``:
        * ``mode="parallel"`` (default) / ``"sequential"`` / ``"auto"`` (the faster of the two
          here, :func:`resolve_scan`): ``u: float32 (..., T, H)``,
          ``is_first: bool (..., T)``, ``x = x0: complex64 (..., L, P)``,
          ``x_init: complex64 (L, P) or (..., L, P)``;
          returns ``(y_L: float32 (..., T, H), xs: complex64 (..., T, L, P))``.
        * ``mode="step"``: ``u: (..., H)``, ``is_first: (...)``, ``x = x_prev: (..., L, P)``;
          returns ``(y: float32 (..., H), x: complex64 (..., L, P))``.
    Submodules are named ``layer_0 … layer_{L-1}`` (each with ``ssm``, ``glu_value``,
    ``glu_gate``, ``norm``). A Python loop runs over layers only, never over time.
    """

    n_layers: int = 1

    @nn.compact
    def __call__(
        self,
        u: jax.Array,
        is_first: jax.Array | None = None,
        x: jax.Array | None = None,
        x_init: jax.Array | None = None,
        mode: Mode = "parallel",
    ) -> tuple[jax.Array, jax.Array]:
        _check_mode(mode)
        L, P = self.n_layers, self.state_size
        batch = u.shape[:-1] if mode == "step" else u.shape[:-2]
        if x is None:
            x = jnp.zeros((*batch, L, P), jnp.complex64)
        if x_init is None:
            x_init = jnp.zeros((L, P), jnp.complex64)
        if x.shape[-2:] != (L, P) or x_init.shape[-2:] != (L, P):
            raise ValueError(
                f"x and x_init must end in (L={L}, P={P}), got {x.shape} and {x_init.shape}"
            )
        y = u
        states = []
        for layer in range(L):
            y, xs = SSMLayer(**self._ssm_kwargs(), name=f"layer_{layer}")(
                y, is_first, x[..., layer, :], x_init[..., layer, :], mode
            )
            states.append(xs)
        return y, jnp.stack(states, axis=-2)
