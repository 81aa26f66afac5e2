"""The speed study on its tiny setting: the JSON schema and the plot, no timing checks."""

import importlib
import json

import pytest


def _load_speed():
    return importlib.import_module("benchmarks.speed")


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    speed = _load_speed()
    out = tmp_path_factory.mktemp("speed")
    result = speed.run("tiny", out, repeats=1)
    return speed, out, result


def test_writes_json_and_png(tiny_run):
    speed, out, result = tiny_run
    assert (out / "speed.png").stat().st_size > 0
    data = json.loads((out / "speed.json").read_text())
    for key in ("cpu_model", "cpu_count", "jax", "flax", "backend", "device"):
        assert key in data["machine"]
    assert data["mode"] == "tiny"
    assert data["matmul_peak"]["flops_per_s"] > 0
    assert data["xla_loop_check"]["counted_times"] > 0


def test_records_schema(tiny_run):
    _, out, _ = tiny_run
    data = json.loads((out / "speed.json").read_text())
    records = data["records"]
    assert {(r["sequence_model"], r["scan"]) for r in records} == {
        ("s3m", "parallel"),
        ("gru", "parallel"),
        ("s3m", "sequential"),
    }
    required = ("sequence_model", "batch_size", "batch_length", "units", "ssm_layers",
                "train_step_ms", "wm_step_ms", "imagine_ms", "flops_per_step",
                "device")  # fmt: skip
    for r in records:
        for key in required:
            assert key in r
        assert r["wm_step_ms"] > 0
        assert r["functions"]["wm_step"]["compile_total_s"] is not None
        if r["scan"] == "parallel":
            assert r["train_step_ms"] > 0 and r["imagine_ms"] > 0
            assert r["flops_per_step"] > 0
            flops = r["functions"]["imagine"]["flops"]
            assert flops["scans"] >= 1 and flops["flops"] >= flops["xla_flops"]
            assert r["imagine_fraction_of_peak"] > 0
            assert r["train_peak_bytes"] > 0
    (ratio,) = data["ratios"]
    assert ratio["gru_over_s3m_train"] > 0 and ratio["sequential_over_parallel_wm"] > 0
    assert {(p["sequence_model"], p["n_envs"]) for p in data["predict"]} == {
        ("s3m", 1),
        ("s3m", 8),
        ("gru", 1),
        ("gru", 8),
    }
    (sampler,) = data["sampler"]  # the tiny setting's 4 x 4 latents at B * T = 8 starts
    assert sampler["setting"] == "tiny" and sampler["shape"] == [8, 4, 4]
    assert sampler["categorical_ms"] > 0 and sampler["inverse_cdf_ms"] > 0
    assert sampler["categorical_over_inverse_cdf"] == pytest.approx(
        sampler["categorical_ms"] / sampler["inverse_cdf_ms"]
    )


def test_markdown_table(tiny_run):
    speed, _, result = tiny_run
    table = speed.markdown(result)
    assert "| tiny | 2 x 4 | s3m |" in table and "gru/s3m train" in table
    assert "| tiny 8 x 4 x 4 |" in table


def test_compile_total_never_negative():
    """lower + compile + the first call's excess over the steady median, clamped at 0."""
    speed = _load_speed()
    info = {"lower_s": 1.0, "compile_s": 2.0, "first_call_s": 4.0}
    assert speed.compile_total(info, 1.5) == pytest.approx(5.5)
    assert speed.compile_total(info, 9.0) == pytest.approx(3.0)  # a first call under the median
