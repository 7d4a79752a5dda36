"""Every public result stays bit-identical to the fixture made from main before the kernel reshape.

``tests/data/fixture.npz`` holds the outputs of a broad set of calls (linear, RK4, nonlinear,
LQR, closed loop, Monte Carlo with dispersion, disturbances and envelope exits), written by
``tests/data/make_fixture.py`` from a wheel of commit 596e598. This test recomputes them with the
installed build and compares bit for bit (NaN equal to NaN, -0.0 different from 0.0), except the
few entries that NumPy's LAPACK computes (see ``LAPACK``).
"""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest
from conftest import same_bits

DATA = Path(__file__).with_name("data")


def _generator():
    spec = importlib.util.spec_from_file_location("make_fixture", DATA / "make_fixture.py")
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


GEN = _generator()
with np.load(DATA / "fixture.npz", allow_pickle=False) as _f:
    EXPECTED = {k: _f[k] for k in _f.files}


# Entries computed by NumPy's LAPACK (``closed_loop_poles`` is ``np.linalg.eigvals`` of A − B K),
# not by quadrs: their last bits follow the CPU kernel OpenBLAS picks (on an AMD EPYC they differ
# from the Intel Xeon's that made the fixture by 1e-14, relatively). They are compared to 1e-12.
LAPACK = {"poles"}


def _same(key: str, got: np.ndarray, want: np.ndarray) -> bool:
    if key.split("/")[-1] in LAPACK:
        return got.shape == want.shape and bool(np.allclose(got, want, rtol=1e-12, atol=0.0))
    return same_bits(got, want)


@pytest.mark.parametrize("section", sorted(GEN.SECTIONS))
def test_bit_identical_to_fixture(section: str) -> None:
    got: dict = {}
    GEN.SECTIONS[section](got)
    want = {k: v for k, v in EXPECTED.items() if k.split("/")[0] == section}
    assert sorted(got) == sorted(want), "the fixture and its generator disagree on the entries"
    bad = [k for k in sorted(want) if not _same(k, np.asarray(got[k]), want[k])]
    assert not bad, f"{len(bad)} of {len(want)} results changed bits, e.g. {bad[:5]}"


def test_the_fixture_is_sensitive() -> None:
    # One ulp in one entry is a difference: the comparison cannot pass by accident.
    k = "nl/f450_plus/sim/x"
    a = EXPECTED[k].copy()
    a.flat[100] = np.nextafter(a.flat[100], np.inf)
    assert not same_bits(a, EXPECTED[k])
    assert same_bits(EXPECTED[k].copy(), EXPECTED[k])


@pytest.mark.slow
@pytest.mark.parametrize("level", ["base", "avx2"])
def test_bit_identical_at_every_simd_level(level: str) -> None:
    # The kernels pick their vector width at run time (QUADRS_SIMD narrows it, read once per
    # process), and every width gives the same bits: the fixture holds in a process forced to a
    # narrower one. (On a CPU without AVX2 both runs use the portable code.)
    import os
    import subprocess
    import sys

    env = {**os.environ, "QUADRS_SIMD": level, "PYTEST_ADDOPTS": ""}
    out = subprocess.run(
        [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-k", "bit_identical_to_fixture",
         str(Path(__file__))],
        env=env, capture_output=True, text=True, timeout=600, stdin=subprocess.DEVNULL,
    )
    assert out.returncode == 0, out.stdout[-2000:] + out.stderr[-2000:]
    assert f"{len(GEN.SECTIONS)} passed" in out.stdout, out.stdout[-2000:]
