"""Tests for r2i_agent.ssm: resettable scan, HiPPO-N init, discretisation, SSM modules.

References are written here in float64 numpy, independent of the code under test:

* values: a plain sequential loop of the reset semantics;
* gradients: the hand-written reverse-mode adjoint of that loop (float64 numpy), which is itself
  checked against central finite differences in float64 (``test_reference_adjoint_matches_fd``).
  Complex inputs enter the JAX loss as separate real and imaginary float32 arrays, so the JAX
  gradients are plain real gradients and no complex-gradient convention is involved.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from r2i_agent.ssm import (
    S5SSM,
    SSMLayer,
    SSMStack,
    complex_to_features,
    discretize,
    hippo_n_init,
    resettable_scan,
    resolve_scan,
    scan_operator,
    scan_step,
    sequential_scan,
)

jax.config.update("jax_enable_x64", False)

# Low XLA optimisation level: it only cuts compile time (dozens of shapes) on a small shared CPU.
_FAST_COMPILE = {"xla_backend_optimization_level": 0}


def _jit(fun, **kw):
    return jax.jit(fun, compiler_options=_FAST_COMPILE, **kw)


# --------------------------------------------------------------------------------------------
# float64 numpy references
# --------------------------------------------------------------------------------------------


def np_scan(a, bu, d, x0, x_init):
    """Sequential float64 loop. All inputs already broadcast: a/bu (..., T, P), d (..., T),
    x0/x_init (..., P). Returns xs (..., T, P)."""
    T = bu.shape[-2]
    xs = np.zeros(bu.shape, np.complex128)
    x = x0
    for t in range(T):
        prev = np.where(d[..., t, None], x_init, x)
        x = a[..., t, :] * prev + bu[..., t, :]
        xs[..., t, :] = x
    return xs


def np_scan_adjoint(a, bu, d, x0, x_init, w):
    """Reverse-mode gradient of loss = sum(Re(conj(w) * xs)) through ``np_scan``, float64.

    Gradients are returned as G = dL/dRe + i dL/dIm for every (broadcast) input. For a
    holomorphic product y = c * x this convention gives G_x = conj(c) G_y and G_c = conj(x) G_y.
    """
    T = bu.shape[-2]
    xs = np_scan(a, bu, d, x0, x_init)
    G = np.zeros(bu.shape, np.complex128)
    G[..., T - 1, :] = w[..., T - 1, :]
    for t in range(T - 2, -1, -1):
        keep = (~d[..., t + 1, None]).astype(np.float64)
        G[..., t, :] = w[..., t, :] + keep * np.conj(a[..., t + 1, :]) * G[..., t + 1, :]
    prev = np.concatenate([x0[..., None, :], xs[..., :-1, :]], axis=-2)
    prev = np.where(d[..., None], x_init[..., None, :], prev)
    g_a = np.conj(prev) * G
    g_bu = G
    g_x0 = (~d[..., 0, None]) * np.conj(a[..., 0, :]) * G[..., 0, :]
    g_xi = np.sum(d[..., None] * np.conj(a) * G, axis=-2)
    return xs, g_a, g_bu, g_x0, g_xi


def _crandn(rng, shape):
    return rng.standard_normal(shape) + 1j * rng.standard_normal(shape)


def _rel_err(got, ref):
    got = np.asarray(got, np.complex128)
    return float(np.max(np.abs(got - ref)) / max(1.0, float(np.max(np.abs(ref)))))


def _sum_to(g, shape):
    """Sum a broadcast gradient back to ``shape`` (leading axes only)."""
    extra = g.ndim - len(shape)
    g = g.sum(axis=tuple(range(extra))) if extra else g
    axes = tuple(i for i, s in enumerate(shape) if s == 1 and g.shape[i] != 1)
    return g.sum(axis=axes, keepdims=True) if axes else g


# --------------------------------------------------------------------------------------------
# Resettable scan: parallel / sequential / step vs float64 loop, values and gradients
# --------------------------------------------------------------------------------------------

# T=1, 2, primes, powers of two and powers of two +- 1, up to 300.
T_VALUES = [1, 2, 3, 4, 5, 7, 8, 9, 13, 16, 17, 31, 32, 33, 64, 65, 97, 127, 128, 211, 256, 300]
BATCHES = [(), (3,), (2, 2)]
A_MODES = ["shared", "full", "time"]  # (P,), (..., T, P), (T, P) broadcast over the batch
XI_MODES = ["shared", "batched"]  # (P,), (..., P)
RESET_PROBS = [0.0, 0.05, 0.2, 0.5, 1.0]


def _make_case(i: int):
    rng = np.random.default_rng(1000 + i)
    T = T_VALUES[i]
    batch = BATCHES[i % 3]
    a_mode = A_MODES[(i // 3) % 3] if batch else A_MODES[i % 2]
    xi_mode = XI_MODES[(i // 2) % 2]
    P = int(rng.integers(1, 7))
    full = (*batch, T, P)
    if a_mode == "shared":
        a_shape = (P,)
    elif a_mode == "time":
        a_shape = (T, P)
    else:
        a_shape = full
    mag = rng.uniform(0.3, 0.999, a_shape)
    mag.flat[0] = 0.999  # a slowly decaying mode
    a = mag * np.exp(1j * rng.uniform(-np.pi, np.pi, a_shape))
    d = rng.random((*batch, T)) < RESET_PROBS[i % len(RESET_PROBS)]
    if i % 4 in (0, 1):
        d[..., 0] = True
    if i % 4 in (0, 2):
        d[..., T - 1] = True
    xi_shape = (P,) if xi_mode == "shared" else (*batch, P)
    case = {
        "a": a,
        "bu": _crandn(rng, full),
        "d": d,
        "x0": _crandn(rng, (*batch, P)),
        "x_init": 2.0 * _crandn(rng, xi_shape),
        "w": _crandn(rng, full),
    }
    return case


def _split(z):
    return np.float32(np.real(z)), np.float32(np.imag(z))


def _jax_loss(fn):
    def loss(a_re, a_im, bu_re, bu_im, x0_re, x0_im, xi_re, xi_im, d, w_re, w_im):
        xs = fn(
            jax.lax.complex(a_re, a_im),
            jax.lax.complex(bu_re, bu_im),
            d,
            jax.lax.complex(x0_re, x0_im),
            jax.lax.complex(xi_re, xi_im),
        )
        return jnp.sum(w_re * xs.real + w_im * xs.imag), xs

    return _jit(jax.value_and_grad(loss, argnums=tuple(range(8)), has_aux=True))


_GRAD_FNS = {"parallel": _jax_loss(resettable_scan), "sequential": _jax_loss(sequential_scan)}
_STEP = jax.jit(scan_step)


@pytest.mark.parametrize("i", range(len(T_VALUES)), ids=[f"T{t}" for t in T_VALUES])
def test_scan_matches_float64_loop(i):
    c = _make_case(i)
    batch_full = c["bu"].shape
    T, P = batch_full[-2:]
    a_b = np.broadcast_to(c["a"], batch_full)
    xi_b = np.broadcast_to(c["x_init"], c["x0"].shape)
    xs_ref, g_a, g_bu, g_x0, g_xi = np_scan_adjoint(a_b, c["bu"], c["d"], c["x0"], xi_b, c["w"])
    g_a = _sum_to(g_a, c["a"].shape)
    g_xi = _sum_to(g_xi, c["x_init"].shape)
    args = (
        *_split(c["a"]),
        *_split(c["bu"]),
        *_split(c["x0"]),
        *_split(c["x_init"]),
        c["d"],
        *_split(c["w"]),
    )
    refs = [g_a, g_bu, g_x0, g_xi]
    for mode, fn in _GRAD_FNS.items():
        (_, xs), grads = fn(*args)
        assert xs.shape == batch_full and xs.dtype == jnp.complex64
        assert _rel_err(xs, xs_ref) < 2e-5, mode
        for k, ref in enumerate(refs):
            g = np.asarray(grads[2 * k], np.float64) + 1j * np.asarray(grads[2 * k + 1])
            assert g.shape == ref.shape
            assert _rel_err(g, ref) < 2e-5, (mode, ["a", "bu", "x0", "x_init"][k])

    # Repeated one-step mode (acting / imagination); inputs sliced in numpy (no eager jax ops).
    a64 = c["a"].astype(np.complex64)
    bu64 = c["bu"].astype(np.complex64)
    xi64 = c["x_init"].astype(np.complex64)
    x, xs_step = c["x0"].astype(np.complex64), []
    for t in range(T):
        a_t = a64 if a64.ndim == 1 else a64[..., t, :]
        x = _STEP(a_t, bu64[..., t, :], c["d"][..., t], x, xi64)
        xs_step.append(x)
    assert _rel_err(np.stack(xs_step, axis=-2), xs_ref) < 2e-5


def test_reference_adjoint_matches_fd():
    """The float64 adjoint used as the gradient reference agrees with finite differences."""
    rng = np.random.default_rng(7)
    batch, T, P = (2,), 6, 3
    a = 0.9 * np.exp(1j * rng.uniform(-3, 3, (*batch, T, P)))
    bu, w = _crandn(rng, (*batch, T, P)), _crandn(rng, (*batch, T, P))
    x0, xi = _crandn(rng, (*batch, P)), _crandn(rng, (*batch, P))
    d = np.zeros((*batch, T), bool)
    d[0, 0] = d[0, 3] = d[1, 5] = True
    inputs = {"a": a, "bu": bu, "x0": x0, "x_init": xi}
    _, *grads = np_scan_adjoint(a, bu, d, x0, xi, w)

    def loss(**kw):
        xs = np_scan(kw["a"], kw["bu"], d, kw["x0"], kw["x_init"])
        return float(np.sum(np.real(np.conj(w) * xs)))

    eps = 1e-6
    for (name, val), g in zip(inputs.items(), grads):
        fd = np.zeros(val.shape, np.complex128)
        for idx in np.ndindex(val.shape):
            for unit in (1.0, 1j):
                plus, minus = val.copy(), val.copy()
                plus[idx] += eps * unit
                minus[idx] -= eps * unit
                diff = loss(**{**inputs, name: plus}) - loss(**{**inputs, name: minus})
                fd[idx] += diff / (2 * eps) * unit
        np.testing.assert_allclose(g, fd, atol=1e-7, err_msg=name)


def test_reset_alignment_and_jit():
    """A reset at t=5 restarts step 5 from x_init (not step 4: official ``ssm/common.py`` pitfall
    1)."""
    P, T = 2, 9
    a = jnp.full((P,), 0.5 + 0.0j, jnp.complex64)
    bu = jnp.ones((T, P), jnp.complex64)
    d = jnp.zeros((T,), bool).at[5].set(True)
    x0 = jnp.full((P,), 4.0 + 0j, jnp.complex64)
    xi = jnp.full((P,), -2.0 + 1j, jnp.complex64)
    xs = jax.jit(resettable_scan)(a, bu, d, x0, xi)
    expect, x = [], 4.0 + 0j
    for t in range(T):
        x = 0.5 * ((-2.0 + 1j) if t == 5 else x) + 1.0
        expect.append(x)
    np.testing.assert_allclose(np.asarray(xs[:, 0]), np.array(expect), rtol=1e-6)


def test_forward_mode_matches_sequential():
    """jax.jvp through the parallel scan (custom JVP) equals jvp through the lax.scan loop."""
    c = _make_case(7)  # T=8, batch (2, 2), a full, resets at t=0
    rng = np.random.default_rng(11)
    primals = [jnp.asarray(c[k], jnp.complex64) for k in ("a", "bu", "x0", "x_init")]
    tangents = [jnp.asarray(_crandn(rng, p.shape), jnp.complex64) for p in primals]

    def f(fn):
        return lambda a, bu, x0, xi: fn(a, bu, c["d"], x0, xi)

    xs_p, dxs_p = jax.jvp(f(resettable_scan), primals, tangents)
    xs_s, dxs_s = jax.jvp(f(sequential_scan), primals, tangents)
    np.testing.assert_allclose(xs_p, xs_s, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(dxs_p, dxs_s, rtol=1e-5, atol=1e-5)


def _random_leaf(rng, shape, reset):
    a = rng.uniform(0.2, 1.0, shape) * np.exp(1j * rng.uniform(-3, 3, shape))
    b = _crandn(rng, shape)
    if reset:  # leaf with a reset folded in: a' = 0, b' = bu + a * x_init
        b = b + a * _crandn(rng, shape)
        a = np.zeros_like(a)
    return a, b


@pytest.mark.parametrize("seed", range(5))
def test_scan_operator_associative(seed):
    rng = np.random.default_rng(seed)
    shape = (4, 7)
    for resets in [(False, False, False), (True, False, True), (False, True, True)]:
        e1, e2, e3 = (_random_leaf(rng, shape, r) for r in resets)
        # Exact algebra in float64 numpy.
        left = scan_operator(scan_operator(e1, e2), e3)
        right = scan_operator(e1, scan_operator(e2, e3))
        for lv, rv in zip(left, right):
            np.testing.assert_allclose(lv, rv, rtol=1e-12, atol=1e-12)
        # And in complex64 JAX.
        j1, j2, j3 = (tuple(jnp.asarray(v, jnp.complex64) for v in e) for e in (e1, e2, e3))
        left = scan_operator(scan_operator(j1, j2), j3)
        right = scan_operator(j1, scan_operator(j2, j3))
        for lv, rv in zip(left, right):
            np.testing.assert_allclose(np.asarray(lv), np.asarray(rv), rtol=1e-5, atol=1e-5)
        # The composite acts on a state as e1 then e2 then e3.
        x = _crandn(rng, shape)
        a, b = scan_operator(scan_operator(e1, e2), e3)
        seq = e3[0] * (e2[0] * (e1[0] * x + e1[1]) + e2[1]) + e3[1]
        np.testing.assert_allclose(a * x + b, seq, rtol=1e-12, atol=1e-12)


def test_scan_shape_errors():
    with pytest.raises(ValueError):
        resettable_scan(jnp.ones(3), jnp.ones((4, 3)), jnp.zeros(5, bool), jnp.ones(3), jnp.ones(3))
    with pytest.raises(ValueError):
        sequential_scan(jnp.ones(2), jnp.ones((4, 3)), jnp.zeros(4, bool), jnp.ones(3), jnp.ones(3))


# --------------------------------------------------------------------------------------------
# HiPPO-N init and discretisation
# --------------------------------------------------------------------------------------------


def _np_normal_hippo(n):
    """Normal part of HiPPO-LegS written entrywise: S_nk = -1/2 (n=k), -sqrt((n+.5)(k+.5))
    below and +sqrt((n+.5)(k+.5)) above the diagonal."""
    S = np.zeros((n, n))
    for i in range(n):
        for k in range(n):
            r = np.sqrt((i + 0.5) * (k + 0.5))
            S[i, k] = -0.5 if i == k else (-r if i > k else r)
    return S


@pytest.mark.parametrize(("block", "blocks"), [(16, 8), (8, 3), (64, 2), (1, 4)])
def test_hippo_n_init(block, blocks):
    lam, V, Vinv = (np.asarray(x, np.complex128) for x in hippo_n_init(block, blocks))
    P = block * blocks
    assert lam.shape == (P,) and V.shape == (P, P) and Vinv.shape == (P, P)
    np.testing.assert_allclose(lam.real, -0.5, atol=1e-6)
    np.testing.assert_allclose(lam, np.tile(lam[:block], blocks))
    np.testing.assert_allclose(V @ V.conj().T, np.eye(P), atol=2e-6)
    np.testing.assert_allclose(Vinv, V.conj().T, atol=1e-7)
    # V diagonalises the normal HiPPO matrix, block by block.
    S = np.kron(np.eye(blocks), _np_normal_hippo(block))
    scale = max(1.0, float(np.abs(lam).max()))
    np.testing.assert_allclose(V @ np.diag(lam) @ Vinv, S, atol=5e-6 * scale)
    # Block-diagonal: nothing couples different blocks.
    mask = np.kron(np.eye(blocks), np.ones((block, block))) == 0
    assert np.all(V[mask] == 0) and np.all(Vinv[mask] == 0)
    # Eigenvalues come in conjugate pairs.
    np.testing.assert_allclose(np.sort(lam.imag), np.sort(-lam.imag), atol=1e-4 * scale)


def test_hippo_block16_imag_range():
    lam = np.asarray(hippo_n_init(16, 8)[0])
    mags = np.abs(lam.imag[:16])
    assert mags.min() == pytest.approx(0.352, abs=1e-3)
    assert mags.max() == pytest.approx(80.97, abs=1e-2)


@pytest.mark.parametrize("method", ["bilinear", "zoh"])
def test_discretize(method):
    rng = np.random.default_rng(3)
    P, H = 12, 5
    lam = rng.uniform(-2.0, -0.01, P) + 1j * rng.uniform(-80, 80, P)
    B = _crandn(rng, (P, H))
    delta = np.exp(rng.uniform(np.log(1e-3), np.log(1e-1), P))
    if method == "bilinear":
        lam_bar = (1 + delta / 2 * lam) / (1 - delta / 2 * lam)
        B_bar = (delta / (1 - delta / 2 * lam))[:, None] * B
    else:
        lam_bar = np.exp(lam * delta)
        B_bar = ((lam_bar - 1) / lam)[:, None] * B
    got_lam, got_B = discretize(
        jnp.asarray(lam, jnp.complex64),
        jnp.asarray(B, jnp.complex64),
        jnp.asarray(delta, jnp.float32),
        method,
    )
    assert got_lam.shape == (P,) and got_B.shape == (P, H)
    assert got_lam.dtype == jnp.complex64 and got_B.dtype == jnp.complex64
    np.testing.assert_allclose(np.asarray(got_lam), lam_bar, rtol=2e-5, atol=1e-6)
    np.testing.assert_allclose(np.asarray(got_B), B_bar, rtol=2e-5, atol=1e-7)
    assert np.all(np.abs(np.asarray(got_lam)) < 1.0)  # stable for Re(Λ) < 0
    if method == "bilinear":
        assert jnp.allclose(discretize(lam, B, delta)[0], got_lam)  # bilinear is the default
    with pytest.raises(ValueError):
        discretize(lam, B, delta, "euler")


def test_complex_to_features_layout():
    x = jnp.arange(2 * 3 * 4 * 5).reshape(2, 3, 4, 5).astype(jnp.float32)
    z = jax.lax.complex(x, -x)
    f = complex_to_features(z)
    assert f.shape == (2, 3, 40) and f.dtype == jnp.float32
    np.testing.assert_array_equal(f[..., 0::2], x.reshape(2, 3, 20))
    np.testing.assert_array_equal(f[..., 1::2], -x.reshape(2, 3, 20))
    np.testing.assert_array_equal(f[0, 0, :4], [0.0, 0.0, 1.0, -1.0])  # layer 0, state 0, 1


# --------------------------------------------------------------------------------------------
# Modules
# --------------------------------------------------------------------------------------------


def _stack_inputs(batch, T, H, L, P, seed=0, xi_batched=False):
    rng = np.random.default_rng(seed)
    u = jnp.asarray(rng.standard_normal((*batch, T, H)), jnp.float32)
    d = rng.random((*batch, T)) < 0.2
    d[..., 0] = True
    d[..., T // 2] = True
    d[..., -1] = True
    x0 = jnp.asarray(_crandn(rng, (*batch, L, P)), jnp.complex64)
    xi_shape = (*batch, L, P) if xi_batched else (L, P)
    x_init = jnp.asarray(_crandn(rng, xi_shape), jnp.complex64)
    return u, jnp.asarray(d), x0, x_init


def test_s5ssm_params_and_init():
    P, H, J = 32, 6, 4
    m = S5SSM(state_size=P, n_blocks=J)
    u = jnp.ones((2, 5, H), jnp.float32)
    params = _jit(m.init)(jax.random.key(0), u)["params"]
    shapes = {k: v.shape for k, v in params.items()}
    assert shapes == {
        "Lambda_re": (P,),
        "Lambda_im": (P,),
        "B": (P, H, 2),
        "C": (H, P, 2),
        "D": (H,),
        "log_step": (P,),
    }
    assert all(v.dtype == jnp.float32 for v in params.values())
    lam, V, Vinv = (np.asarray(x, np.complex128) for x in hippo_n_init(P // J, J))
    np.testing.assert_allclose(params["Lambda_re"], lam.real)
    np.testing.assert_allclose(params["Lambda_im"], lam.imag)
    ls = np.asarray(params["log_step"])
    assert np.all(ls >= np.log(1e-3)) and np.all(ls <= np.log(1e-1))
    # B̃ = V⁻¹ B₀ with B₀ real: V B̃ must be real.
    B = np.asarray(params["B"][..., 0]) + 1j * np.asarray(params["B"][..., 1])
    B0 = V @ B
    assert np.abs(B0.imag).max() < 1e-5
    # C̃ = C₀ V: C̃ V⁻¹ recovers C₀.
    C = np.asarray(params["C"][..., 0]) + 1j * np.asarray(params["C"][..., 1])
    assert np.abs(C @ Vinv).std() > 0  # non-degenerate
    # Initial scales with a big sample: std(B₀) ≈ 1/√P, std(Re/Im C₀) ≈ 1/√P (S5) or 1/√(PH).
    P2, H2 = 256, 64
    for c_init, c_std in [("s5", 1 / np.sqrt(P2)), ("r2i", 1 / np.sqrt(P2 * H2))]:
        p2 = _jit(S5SSM(state_size=P2, c_init=c_init).init)(jax.random.key(1), jnp.ones((1, H2)))
        p2 = p2["params"]
        lam2, V2, Vinv2 = (np.asarray(x, np.complex128) for x in hippo_n_init(P2 // 8, 8))
        B0 = V2 @ (np.asarray(p2["B"][..., 0]) + 1j * np.asarray(p2["B"][..., 1]))
        C0 = (np.asarray(p2["C"][..., 0]) + 1j * np.asarray(p2["C"][..., 1])) @ Vinv2
        assert np.std(B0.real) == pytest.approx(1 / np.sqrt(P2), rel=0.05)
        assert np.std(C0.real) == pytest.approx(c_std, rel=0.05)
        assert np.std(C0.imag) == pytest.approx(c_std, rel=0.05)
        assert np.std(np.asarray(p2["D"])) == pytest.approx(1.0, rel=0.3)


@pytest.mark.parametrize("method", ["bilinear", "zoh"])
def test_s5ssm_matches_numpy(method):
    """S5SSM output against a float64 numpy evaluation of its own parameters."""
    P, H, T, batch = 16, 5, 11, (3,)
    m = S5SSM(state_size=P, n_blocks=2, discretization=method)
    u, d, x0, xi = _stack_inputs(batch, T, H, 1, P, seed=4)
    x0, xi = x0[..., 0, :], xi[0]
    params = _jit(m.init)(jax.random.key(2), u, d, x0, xi)
    y, xs = _jit(m.apply)(params, u, d, x0, xi)
    p = jax.tree_util.tree_map(lambda v: np.asarray(v, np.float64), params["params"])
    lam = p["Lambda_re"] + 1j * p["Lambda_im"]
    B = p["B"][..., 0] + 1j * p["B"][..., 1]
    C = p["C"][..., 0] + 1j * p["C"][..., 1]
    delta = np.exp(p["log_step"])
    if method == "bilinear":
        lam_bar = (1 + delta / 2 * lam) / (1 - delta / 2 * lam)
        B_bar = (delta / (1 - delta / 2 * lam))[:, None] * B
    else:
        lam_bar = np.exp(lam * delta)
        B_bar = ((lam_bar - 1) / lam)[:, None] * B
    u64 = np.asarray(u, np.float64)
    bu = np.einsum("ph,...th->...tp", B_bar, u64)
    xs_ref = np_scan(
        np.broadcast_to(lam_bar, bu.shape),
        bu,
        np.asarray(d),
        np.asarray(x0, np.complex128),
        np.broadcast_to(np.asarray(xi, np.complex128), x0.shape),
    )
    y_ref = np.real(np.einsum("hp,...tp->...th", C, xs_ref)) + p["D"] * u64
    assert _rel_err(xs, xs_ref) < 2e-5
    assert _rel_err(y, y_ref) < 2e-5


@pytest.mark.parametrize(
    ("batch", "xi_batched", "method"),
    [((2,), False, "bilinear"), ((2, 3), True, "bilinear"), ((), False, "zoh")],
)
def test_stack_modes_agree(batch, xi_batched, method):
    L, P, H, T = 2, 16, 8, 13
    m = SSMStack(n_layers=L, state_size=P, n_blocks=2, discretization=method)
    u, d, x0, xi = _stack_inputs(batch, T, H, L, P, seed=1, xi_batched=xi_batched)
    params = _jit(m.init)(jax.random.key(0), u, d, x0, xi)
    run = _jit(m.apply, static_argnames="mode")
    y_par, xs_par = run(params, u, d, x0, xi, mode="parallel")
    y_seq, xs_seq = run(params, u, d, x0, xi, mode="sequential")
    assert y_par.shape == (*batch, T, H) and y_par.dtype == jnp.float32
    assert xs_par.shape == (*batch, T, L, P) and xs_par.dtype == jnp.complex64
    np.testing.assert_allclose(y_par, y_seq, atol=2e-5)
    np.testing.assert_allclose(xs_par, xs_seq, atol=2e-5)

    step = _jit(lambda p, u_t, d_t, x: m.apply(p, u_t, d_t, x, xi, method="step"))
    x = x0
    for t in range(T):
        y_t, x = step(params, u[..., t, :], d[..., t], x)
        assert y_t.shape == (*batch, H) and x.shape == (*batch, L, P)
        np.testing.assert_allclose(y_t, y_par[..., t, :], atol=2e-5)
        np.testing.assert_allclose(x, xs_par[..., t, :, :], atol=2e-5)
    # mode="step" through __call__ is the same thing as .step
    y_t2, x2 = run(params, u[..., 0, :], d[..., 0], x0, xi, mode="step")
    np.testing.assert_allclose(y_t2, y_par[..., 0, :], atol=2e-5)
    np.testing.assert_allclose(x2, xs_par[..., 0, :, :], atol=2e-5)


def test_auto_mode_is_the_sequential_scan_on_cpu():
    """``mode="auto"`` (the config default) resolves per backend: on this CPU to the
    sequential scan, whose results it gives bit for bit; explicit modes pass through."""
    assert jax.default_backend() == "cpu"
    assert resolve_scan("auto") == "sequential"
    assert [resolve_scan(m) for m in ("parallel", "sequential", "step")] == [
        "parallel", "sequential", "step"
    ]  # fmt: skip
    m = SSMStack(n_layers=2, state_size=16, n_blocks=2)
    u, d, x0, xi = _stack_inputs((2,), 9, 8, 2, 16, seed=4, xi_batched=False)
    params = _jit(m.init)(jax.random.key(0), u, d, x0, xi)
    run = _jit(m.apply, static_argnames="mode")
    for a, b in zip(
        run(params, u, d, x0, xi, mode="auto"), run(params, u, d, x0, xi, mode="sequential")
    ):
        np.testing.assert_array_equal(a, b)


def test_stack_gradients_finite_and_modes_agree():
    L, P, H, T, batch = 2, 16, 8, 17, (2,)
    m = SSMStack(n_layers=L, state_size=P, n_blocks=2)
    u, d, x0, xi = _stack_inputs(batch, T, H, L, P, seed=2)
    params = _jit(m.init)(jax.random.key(3), u, d, x0, xi)

    def loss(params, u, x0, xi, mode):
        y, xs = m.apply(params, u, d, x0, xi, mode=mode)
        feats = complex_to_features(xs)
        return jnp.mean(y**2) + jnp.mean(jnp.sin(feats))

    grad = _jit(jax.grad(loss, argnums=(0, 1, 2, 3)), static_argnames="mode")
    g_par = grad(params, u, x0, xi, mode="parallel")
    g_seq = grad(params, u, x0, xi, mode="sequential")
    leaves_par = jax.tree_util.tree_leaves(g_par)
    leaves_seq = jax.tree_util.tree_leaves(g_seq)
    assert all(bool(jnp.all(jnp.isfinite(g))) for g in leaves_par)
    assert any(float(jnp.abs(g).max()) > 0 for g in leaves_par)
    for gp, gs in zip(leaves_par, leaves_seq):
        scale = max(1e-3, float(jnp.abs(gs).max()))
        np.testing.assert_allclose(gp, gs, atol=1e-4 * scale)
    # Every SSM parameter of every layer receives gradient.
    for layer in range(L):
        for name, g in g_par[0]["params"][f"layer_{layer}"]["ssm"].items():
            assert float(jnp.abs(g).max()) > 0, (layer, name)


def test_layer_and_defaults():
    P, H, T = 16, 8, 6
    layer = SSMLayer(state_size=P, n_blocks=2)
    u = jnp.asarray(np.random.default_rng(0).standard_normal((3, T, H)), jnp.float32)
    params = _jit(layer.init)(jax.random.key(0), u)
    assert set(params["params"]) == {"ssm", "glu_value", "glu_gate", "norm"}
    run = _jit(layer.apply, static_argnames="mode")
    out, xs = run(params, u)  # defaults: no resets, zero x0 and x_init
    assert out.shape == (3, T, H) and xs.shape == (3, T, P)
    # Post-LayerNorm: zero mean, unit variance per position (scale 1, bias 0 at init).
    np.testing.assert_allclose(out.mean(-1), 0.0, atol=1e-5)
    np.testing.assert_allclose(out.var(-1), 1.0, rtol=1e-3)
    zeros = jnp.zeros((3, P), jnp.complex64)
    out2, xs2 = run(params, u, jnp.zeros((3, T), bool), zeros, zeros[0], mode="sequential")
    np.testing.assert_allclose(out, out2, atol=2e-5)
    with pytest.raises(ValueError):
        layer.apply(params, u, mode="convolution")
    with pytest.raises(ValueError):
        jax.eval_shape(S5SSM(state_size=10, n_blocks=4).init, jax.random.key(0), u)


def test_clip_eigs_keeps_a_long_scan_finite() -> None:
    """Issue 19: with Re Λ driven positive (as an unconstrained update can) a 1024-step scan
    overflows; ``clip_eigs`` (S5's min(Re Λ, -1e-4)) keeps it finite, and at the HiPPO init
    (Re Λ = -0.5) it changes nothing."""
    P, H, T = 8, 4, 1024
    u = jnp.ones((1, T, H), jnp.float32)
    outputs = {}
    for clip in (False, True):
        module = S5SSM(state_size=P, n_blocks=1, clip_eigs=clip)
        params = module.init(jax.random.key(0), u)
        y_init, _ = module.apply(params, u)
        grown = jax.tree.map(lambda x: x, params)
        grown["params"]["Lambda_re"] = jnp.full((P,), 2.0, jnp.float32)  # |Λ̄| = 1.1 / 0.9
        grown["params"]["Lambda_im"] = jnp.zeros((P,), jnp.float32)
        grown["params"]["log_step"] = jnp.full((P,), np.log(0.1), jnp.float32)
        y, xs = module.apply(grown, u)
        outputs[clip] = (np.asarray(y_init), bool(np.all(np.isfinite(np.asarray(xs)))))
    np.testing.assert_array_equal(outputs[False][0], outputs[True][0])
    assert not outputs[False][1] and outputs[True][1]


def _tf32(x: jax.Array) -> jax.Array:
    """Round float32 values to TF32's 10-bit mantissa (round to nearest), as a TF32 matmul
    upstream would leave them."""
    bits = jax.lax.bitcast_convert_type(jnp.asarray(x, jnp.float32), jnp.uint32)
    bits = (bits + jnp.uint32(0x1000)) & jnp.uint32(0xFFFFE000)
    return jax.lax.bitcast_convert_type(bits, jnp.float32)


def test_ssm_matmuls_are_full_precision_and_modes_agree_under_tf32_rounding():
    """Issue 18 item 5: the SSM's B̄u and C̃x ask for HIGHEST precision in every mode (so TF32
    GPUs keep them in float32), and with TF32-rounded inputs and parameters the parallel,
    sequential and one-step paths still agree, and match a float64 recurrence."""
    L, P, H, T = 2, 16, 8, 24
    m = SSMStack(n_layers=L, state_size=P, n_blocks=2)
    u, d, x0, xi = _stack_inputs((2,), T, H, L, P, seed=5)
    params = jax.tree.map(_tf32, _jit(m.init)(jax.random.key(1), u, d, x0, xi))
    u = _tf32(u)
    for mode, args in (("parallel", (u, d)), ("sequential", (u, d)), ("step", (u[:, 0], d[:, 0]))):
        apply = functools.partial(m.apply, x=x0, x_init=xi, mode=mode)
        jaxpr = jax.make_jaxpr(apply)(params, *args)
        dots = [e for e in _all_eqns(jaxpr.jaxpr) if e.primitive.name == "dot_general"]
        ssm_dots = [e for e in dots if e.params["precision"] is not None]
        assert len(ssm_dots) == 2 * L, mode  # B̄u and C̃x per layer; the GLU keeps the default
        for eqn in ssm_dots:
            assert all(p == jax.lax.Precision.HIGHEST for p in eqn.params["precision"])
    run = _jit(m.apply, static_argnames="mode")
    y_par, xs_par = run(params, u, d, x0, xi, mode="parallel")
    y_seq, xs_seq = run(params, u, d, x0, xi, mode="sequential")
    np.testing.assert_allclose(y_par, y_seq, atol=2e-5)
    np.testing.assert_allclose(xs_par, xs_seq, atol=2e-5)
    step = _jit(lambda p, u_t, d_t, x: m.apply(p, u_t, d_t, x, xi, method="step"))
    x = x0
    for t in range(T):
        y_t, x = step(params, u[:, t], d[:, t], x)
        np.testing.assert_allclose(y_t, y_par[:, t], atol=2e-5)
    # The first layer's states against a float64 recurrence on the same rounded numbers.
    ssm = params["params"]["layer_0"]["ssm"]
    lam = np.asarray(ssm["Lambda_re"], np.float64) + 1j * np.asarray(ssm["Lambda_im"], np.float64)
    b = np.asarray(ssm["B"][..., 0], np.float64) + 1j * np.asarray(ssm["B"][..., 1], np.float64)
    lam_bar, b_bar = (np.asarray(v, np.complex128) for v in discretize(
        jnp.asarray(lam, jnp.complex64), jnp.asarray(b, jnp.complex64),
        jnp.exp(ssm["log_step"]), "bilinear"))  # fmt: skip
    u64, first = np.asarray(u, np.float64), np.asarray(d)
    state = np.asarray(x0[:, 0], np.complex128)
    init = np.broadcast_to(np.asarray(xi, np.complex128)[..., 0, :], state.shape)
    for t in range(T):
        state = np.where(first[:, t, None], init, state)
        state = lam_bar * state + u64[:, t] @ b_bar.T
        np.testing.assert_allclose(np.asarray(xs_par[:, t, 0]), state, rtol=1e-4, atol=1e-5)


def _all_eqns(jaxpr):
    """Every equation of a jaxpr, inside scans and other sub-jaxprs too."""
    for eqn in jaxpr.eqns:
        yield eqn
        for value in eqn.params.values():
            for sub in value if isinstance(value, tuple | list) else (value,):
                inner = getattr(sub, "jaxpr", None)
                if inner is not None:
                    yield from _all_eqns(getattr(inner, "jaxpr", inner))
