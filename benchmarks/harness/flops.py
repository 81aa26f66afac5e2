"""What a compiled JAX function costs: its time, its FLOPs (scan bodies counted once per
iteration), its memory and its XLA ops' time by part; and the machine's matmul peak.

JAX is imported on first use, so that a study can pick ``JAX_PLATFORMS`` before it loads.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from typing import Any


def timed(fn: Callable[..., Any], *args: Any) -> tuple[float, Any]:
    """(seconds, output) of ``fn(*args)``, to ``block_until_ready``."""
    import jax

    t = time.perf_counter()
    out = jax.block_until_ready(fn(*args))
    return time.perf_counter() - t, out


def matmul_peak(n: int, repeats: int) -> dict[str, Any]:
    """FLOP/s of one large float32 matmul, the machine's practical peak."""
    import jax
    import jax.numpy as jnp

    a = jax.random.normal(jax.random.key(0), (n, n), jnp.float32)
    b = jax.random.normal(jax.random.key(1), (n, n), jnp.float32)
    f = jax.jit(jnp.matmul).lower(a, b).compile()
    jax.block_until_ready(f(a, b))
    times = [timed(f, a, b)[0] for _ in range(repeats)]
    return {"n": n, "times_s": times, "flops": 2.0 * n**3, "flops_per_s": 2.0 * n**3 / min(times)}


def cost_flops(compiled: Any) -> float:
    """XLA's FLOP count of a compiled function (its ``cost_analysis()``)."""
    cost = compiled.cost_analysis()
    if isinstance(cost, list | tuple):  # older jax: one dict per computation
        cost = cost[0]
    return float(cost.get("flops", 0.0))


def xla_counts_loop_body_once() -> dict[str, Any]:
    """Does XLA's cost analysis count a ``lax.scan`` body once or per iteration? (toy check)"""
    import jax
    import jax.numpy as jnp

    x = jnp.ones((64, 64), jnp.float32)

    def looped(x):
        return jax.lax.scan(lambda c, _: (jnp.tanh(c @ c), None), x, None, length=8)[0]

    loop = cost_flops(jax.jit(looped).lower(x).compile())
    body = cost_flops(jax.jit(lambda c: jnp.tanh(c @ c)).lower(x).compile())
    ratio = loop / body
    return {"loop_length": 8, "loop_flops": loop, "body_flops": body, "counted_times": ratio,
            "counts_body_once": bool(ratio < 1.5)}  # fmt: skip


def _body_cost(closed: Any) -> float:
    import jax
    from jax.extend import core as jcore

    avals = [jax.ShapeDtypeStruct(v.aval.shape, v.aval.dtype) for v in closed.jaxpr.invars]
    return cost_flops(jax.jit(jcore.jaxpr_as_fun(closed)).lower(*avals).compile())


def _loop_correction(jaxpr: Any, stats: dict[str, int]) -> float:
    """FLOPs XLA leaves out: (length - 1) more copies of every scan body, nested included."""
    from jax.extend import core as jcore

    extra = 0.0
    for eqn in jaxpr.eqns:
        name = eqn.primitive.name
        if name == "scan":
            body, length = eqn.params["jaxpr"], int(eqn.params["length"])
            inner = _loop_correction(body.jaxpr, stats)
            extra += length * inner + (length - 1) * _body_cost(body)
            stats["scans"] += 1
        elif name == "while":
            stats["uncorrected_whiles"] += 1  # trip count unknown statically
        elif name == "cond":
            extra += max(_loop_correction(b.jaxpr, stats) for b in eqn.params["branches"])
        else:
            for sub in jcore.jaxprs_in_params(eqn.params):
                extra += _loop_correction(sub, stats)
    return extra


def count_flops(fn: Any, compiled: Any, args: tuple, body_once: bool) -> dict[str, Any]:
    """XLA's FLOPs of ``compiled`` (``fn`` jitted on ``args``) and, where XLA counts a loop body
    once (``body_once``), the ``length - 1`` more copies of every ``lax.scan`` body of ``fn``'s
    jaxpr, each compiled alone and costed (nested scans recursively)."""
    import jax

    raw = cost_flops(compiled)
    stats = {"scans": 0, "uncorrected_whiles": 0}
    extra = 0.0
    if body_once:
        extra = _loop_correction(jax.make_jaxpr(fn)(*args).jaxpr, stats)
    return {"xla_flops": raw, "loop_correction": extra, "flops": raw + extra, **stats}


def compiled_memory(compiled: Any) -> dict[str, Any]:
    """XLA's ``memory_analysis()`` of a compiled function, in bytes, and its peak (arguments +
    outputs + temporaries - aliased); empty where XLA gives none."""
    m = compiled.memory_analysis()
    if m is None:
        return {}
    fields = ("argument", "output", "alias", "temp", "generated_code")
    out = {f"{f}_bytes": int(getattr(m, f"{f}_size_in_bytes", 0)) for f in fields}
    out["peak_bytes"] = (
        out["argument_bytes"] + out["output_bytes"] + out["temp_bytes"] - out["alias_bytes"]
    )
    return out


def op_times(
    compiled: Any, args: tuple, calls: int, part_of: Callable[[str], str]
) -> dict[str, float]:
    """Seconds per call of a compiled JAX function's XLA ops, summed by ``part_of(op_name)``
    (the ``op_name`` metadata, i.e. the jitted function's named scopes and modules), from one
    ``jax.profiler`` trace of ``calls`` calls after a warm-up call."""
    import collections
    import glob
    import gzip
    import re
    import tempfile

    import jax

    pattern = r"^\s+%([\w.\-]+) = .*?metadata=\{op_name=\"([^\"]+)\""
    names = {m.group(1): m.group(2) for m in re.finditer(pattern, compiled.as_text(), re.M)}
    jax.block_until_ready(compiled(*args))
    with tempfile.TemporaryDirectory() as folder:
        jax.profiler.start_trace(folder)
        for _ in range(calls):
            jax.block_until_ready(compiled(*args))
        jax.profiler.stop_trace()
        trace = sorted(glob.glob(f"{folder}/plugins/profile/*/*.trace.json.gz"))[-1]
        with gzip.open(trace) as file:
            events = json.load(file)["traceEvents"]
    seconds: collections.Counter[str] = collections.Counter()
    for event in events:
        if event.get("ph") == "X" and event.get("name") in names:
            seconds[part_of(names[event["name"]])] += event["dur"] / 1e6 / calls
    return dict(seconds.most_common())
