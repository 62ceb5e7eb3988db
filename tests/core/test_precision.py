"""lt_core.precision: "auto" picks bf16 only where the device computes it natively."""

from __future__ import annotations

import warnings

import pytest
import torch

from lt_core import precision
from lt_core.pipeline import PipelineConfig, PosePipeline

AMD_EPYC_FLAGS = "fpu vme de pse tsc msr pae mce cx8 apic sse sse2 avx avx2 fma bmi2 sha_ni"
SAPPHIRE_RAPIDS_FLAGS = AMD_EPYC_FLAGS + " avx512f avx512bw avx512_bf16 amx_bf16 amx_tile"


@pytest.fixture
def cpuinfo(monkeypatch):
    """Set the text of /proc/cpuinfo that ``cpu_has_bf16`` reads (its cache cleared around it)."""

    class FakePath:
        text: str | None = None

        def __init__(self, path):
            assert str(path) == "/proc/cpuinfo"

        def read_text(self):
            if FakePath.text is None:
                raise OSError("no /proc here")
            return FakePath.text

    def set_text(text: str | None) -> None:
        FakePath.text = text
        precision.cpu_has_bf16.cache_clear()

    monkeypatch.setattr(precision, "Path", FakePath)
    yield set_text
    precision.cpu_has_bf16.cache_clear()


def test_cpu_has_bf16_reads_the_cpu_flags(cpuinfo):
    cpuinfo(f"processor\t: 0\nmodel name\t: AMD EPYC\nflags\t\t: {AMD_EPYC_FLAGS}\n")
    assert not precision.cpu_has_bf16()
    cpuinfo(f"processor\t: 0\nflags\t\t: {SAPPHIRE_RAPIDS_FLAGS}\n")
    assert precision.cpu_has_bf16()
    cpuinfo("processor\t: 0\nFeatures\t: fp asimd evtstrm aes sha2 bf16 i8mm\n")  # ARMv8.6
    assert precision.cpu_has_bf16()
    cpuinfo(None)  # not Linux
    assert not precision.cpu_has_bf16()


@pytest.mark.parametrize("native", [False, True])
def test_resolve_precision(monkeypatch, native):
    monkeypatch.setattr(precision, "cpu_has_bf16", lambda: native)
    assert precision.resolve_precision("auto", "cpu") == ("bf16" if native else "fp32")
    assert precision.resolve_precision("fp32", "cpu") == "fp32"
    assert precision.resolve_precision("bf16", "cpu") == "bf16"  # forced: honoured
    warning = precision.precision_warning("bf16", "cpu")
    assert (warning is None) == native
    if warning:
        assert "emulated" in warning
    assert precision.precision_warning("auto", "cpu") is None
    assert precision.precision_warning("fp32", "cpu") is None
    with pytest.raises(ValueError, match="precision must be one of"):
        precision.resolve_precision("fp16", "cpu")


def test_autocast_of_a_resolved_precision():
    x = torch.randn(4, 8)
    w = torch.randn(8, 8)
    with precision.autocast("fp32", "cpu"):
        assert (x @ w).dtype == torch.float32
    with precision.autocast("bf16", "cpu"):
        assert (x @ w).dtype == torch.bfloat16


@pytest.mark.parametrize("native", [False, True])
def test_pipeline_resolves_auto_once(monkeypatch, native):
    monkeypatch.setattr(precision, "cpu_has_bf16", lambda: native)
    assert PipelineConfig().precision == "auto"
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # auto never warns
        pipe = PosePipeline(PipelineConfig(model="tiny_alg"))
    assert pipe.precision == ("bf16" if native else "fp32")
    assert PosePipeline(PipelineConfig(model="tiny_alg", precision="fp32")).precision == "fp32"


def test_pipeline_warns_when_bf16_is_forced_where_it_is_emulated(monkeypatch):
    monkeypatch.setattr(precision, "cpu_has_bf16", lambda: False)
    with pytest.warns(RuntimeWarning, match="emulated"):
        pipe = PosePipeline(PipelineConfig(model="tiny_alg", precision="bf16"))
    assert pipe.precision == "bf16"  # what the user asked for, slow or not
    monkeypatch.setattr(precision, "cpu_has_bf16", lambda: True)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        PosePipeline(PipelineConfig(model="tiny_alg", precision="bf16"))


def test_benchmark_dtypes_skip_emulated_bf16(monkeypatch, capsys):
    from lt_core.benchmarks import models, pipeline

    monkeypatch.setattr(models, "cpu_has_bf16", lambda: False)
    assert models.default_dtypes() == (("fp32",), models.BF16_SKIPPED)
    monkeypatch.setattr(models, "cpu_has_bf16", lambda: True)
    assert models.default_dtypes() == (("fp32", "bf16"), None)

    monkeypatch.setattr(models, "cpu_has_bf16", lambda: False)
    models.main(["--presets", "tiny_alg", "--repeats", "1", "--threads", "1"])
    out = capsys.readouterr().out
    assert "bf16 skipped: this CPU has no bf16 units" in out
    assert "| tiny_alg | fp32 |" in out and "| tiny_alg | bf16 |" not in out

    calls = []
    monkeypatch.setattr(pipeline, "bench_pipeline", lambda preset, p, *a: calls.append(p) or [])
    pipeline.main(["--presets", "tiny_alg"])
    assert calls == ["fp32"] and "bf16 skipped" in capsys.readouterr().out
