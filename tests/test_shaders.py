"""Shader snippets: exact float32 literals, the bounded Horner order, real compilers.

GLSL and HLSL go through glslang (``glslangValidator``, Debian ``glslang-tools``); WGSL
through naga inside wgpu-native (PyPI ``wgpu``), which needs an adapter: without a GPU
that is Mesa's llvmpipe (Debian ``libegl1 libgl1-mesa-dri``). Where a compiler is
missing the test is skipped locally but fails under CI (``CI=true``).
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess

import numpy as np
import pytest

from meshprep import approx, shaders

CI = os.environ.get("CI", "").lower() == "true"

CASES = [
    (theta, degree, domain)
    for domain in approx.DOMAINS
    for theta, degree in [(0.96875, 2), (0.5, 1), (0.9, 0), (0.0, 4), (1.0, 3), (0.999, 8)]
]


def missing(what: str) -> None:
    if CI:
        pytest.fail(f"{what} is not installed; .ci/run must install it")
    pytest.skip(f"{what} is not installed")


def literals(text: str) -> list[str]:
    code = "\n".join(line for line in text.splitlines() if not line.lstrip().startswith("//"))
    return re.findall(r"-?\d+\.\d+", code)


def test_float32_literals_round_trip_exactly():
    rng = np.random.default_rng(0)
    values = np.concatenate([
        rng.uniform(-10, 10, 20000).astype(np.float32),
        (rng.normal(size=5000) * 10.0 ** rng.integers(-8, 8, 5000)).astype(np.float32),
        np.array([1.0, -0.5, 1.5, 2.0, 1 / 3, 0.1], np.float32),
    ])
    for v in values:
        text = shaders.float32_literal(float(v))
        assert np.float32(text) == v  # parsed straight to float32, as a compiler does
        assert np.float32(float(text)) == v  # via double, then float32
        assert "." in text and "e" not in text.lower()
    with pytest.raises(ValueError):
        shaders.float32_literal(0.1)


@pytest.mark.parametrize("theta, degree, domain", CASES)
@pytest.mark.parametrize("language", shaders.LANGUAGES)
def test_snippet_prints_the_bounded_horner_scheme(theta, degree, domain, language):
    fit = approx.fit(theta, degree, domain=domain)
    text = shaders.snippet(fit, language)
    assert "fastNormalize" in text
    assert f"theta = {theta!r}" in text and domain in text
    assert f"{fit.max_rel_error_f32:.3e}" in text
    # The literals, in order, are the float32 coefficients from the highest power down.
    found = [float(np.float32(s)) for s in literals(text)]
    assert found == list(fit.coefficients_f32[::-1]) if degree else found == []
    # Evaluating the printed scheme gives what the bound was computed for.
    d = np.linspace(fit.d_min, 1, 1001).astype(np.float32)
    p = np.full_like(d, np.float32(found[0])) if degree else np.ones_like(d)
    for c in found[1:]:
        p = p * d + np.float32(c)
    err = np.abs(1 - np.sqrt(d.astype(np.float64)) * p.astype(np.float64)).max()
    assert err <= fit.max_rel_error_f32


def test_unknown_language():
    with pytest.raises(ValueError):
        shaders.snippet(approx.fit(0.9, 1), "metal")


GLSL_MAIN = """#version 450
layout(location = 0) in vec3 vNormal;
layout(location = 0) out vec4 color;
{snippet}
void main() {{ color = vec4(fastNormalize(vNormal), 1.0); }}
"""

GLSL_ES_MAIN = """#version 300 es
precision highp float;
in vec3 vNormal;
out vec4 color;
{snippet}
void main() {{ color = vec4(fastNormalize(vNormal), 1.0); }}
"""

HLSL_MAIN = """{snippet}
float4 main(float3 normal : NORMAL) : SV_Target
{{
    return float4(fastNormalize(normal), 1.0);
}}
"""

WGSL_MAIN = """{snippet}
@fragment
fn main(@location(0) normal: vec3<f32>) -> @location(0) vec4<f32> {{
    return vec4<f32>(fastNormalize(normal), 1.0);
}}
"""


@pytest.fixture(scope="module")
def glslang() -> str:
    path = shutil.which("glslangValidator")
    if path is None:
        missing("glslangValidator (Debian package glslang-tools)")
    return path


def compile_glslang(glslang: str, tmp_path, name: str, source: str, *flags: str) -> None:
    src = tmp_path / name
    src.write_text(source)
    spirv = tmp_path / f"{name}.spv"
    output = ["-o", str(spirv)] if "-V" in flags else []  # without -V: validation only
    run = subprocess.run([glslang, *flags, *output, str(src)], capture_output=True, text=True)
    assert run.returncode == 0, run.stdout + run.stderr
    assert not output or spirv.stat().st_size > 0


@pytest.mark.parametrize("theta, degree, domain", CASES)
def test_glsl_compiles(glslang, tmp_path, theta, degree, domain):
    snippet = shaders.glsl(approx.fit(theta, degree, domain=domain))
    compile_glslang(glslang, tmp_path, "a.frag", GLSL_MAIN.format(snippet=snippet), "-V")
    compile_glslang(glslang, tmp_path, "b.frag", GLSL_ES_MAIN.format(snippet=snippet))


@pytest.mark.parametrize("theta, degree, domain", CASES)
def test_hlsl_compiles(glslang, tmp_path, theta, degree, domain):
    snippet = shaders.hlsl(approx.fit(theta, degree, domain=domain))
    compile_glslang(glslang, tmp_path, "a.hlsl", HLSL_MAIN.format(snippet=snippet),
                    "-D", "-V", "-S", "frag", "-e", "main")


def test_glslang_rejects_a_broken_snippet(glslang, tmp_path):
    broken = shaders.glsl(approx.fit(0.9, 2)).replace("float p", "flot p")
    src = tmp_path / "bad.frag"
    src.write_text(GLSL_MAIN.format(snippet=broken))
    assert subprocess.run([glslang, "-V", "-o", str(tmp_path / "x.spv"), str(src)],
                          capture_output=True).returncode != 0


@pytest.fixture(scope="module")
def wgpu_device():
    try:
        import wgpu
    except ImportError:
        missing("the wgpu package (PyPI wgpu)")
    adapter = wgpu.gpu.request_adapter_sync(power_preference="low-power")
    if adapter is None:
        missing("a wgpu adapter (Mesa llvmpipe: Debian libegl1 libgl1-mesa-dri)")
    return adapter.request_device_sync()


@pytest.mark.parametrize("theta, degree, domain", CASES)
def test_wgsl_compiles_with_naga(wgpu_device, theta, degree, domain):
    snippet = shaders.wgsl(approx.fit(theta, degree, domain=domain))
    module = wgpu_device.create_shader_module(code=WGSL_MAIN.format(snippet=snippet))
    assert module is not None


def test_naga_rejects_a_broken_snippet(wgpu_device):
    import wgpu

    broken = shaders.wgsl(approx.fit(0.9, 2)).replace("let d", "let e")
    with pytest.raises(wgpu.GPUError):
        wgpu_device.create_shader_module(code=WGSL_MAIN.format(snippet=broken))
