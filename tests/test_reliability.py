"""Reliability (issue 11): results are never lost (atomic saves, exact paths, no silent
overwrite), bad files are refused with one error type, kept arrays are copies, and every bad
input is named."""

from __future__ import annotations

import io
import json
import os
import zipfile

import numpy as np
import pytest

import quadrs as qr
from quadrs import mc_result

F450 = qr.QuadParams.preset("f450")


def small_study(**kw):
    base = dict(runs=40, steps=15, seed=3, dispersion=qr.Dispersion(mass=0.1, inertia=0.05),
                initial=qr.InitialState(std=[0.1] * 3 + [0.0] * 9))
    base.update(kw)
    return qr.MonteCarlo(F450, **base)


@pytest.fixture(scope="module")
def result():
    return small_study().run(keep=3)


def assert_same(a, b):
    for k in ("t", "mean", "std", "min", "max", "count", "trajectories", "final", "status", "status_step",
              "saturated_steps", "max_tilt"):
        va, vb = getattr(a, k), getattr(b, k)
        if va is None or vb is None:
            assert va is None and vb is None, k
        else:
            np.testing.assert_array_equal(va, vb, err_msg=k)
    assert sorted(a.samples) == sorted(b.samples)
    for k in a.samples:
        np.testing.assert_array_equal(a.samples[k], b.samples[k], err_msg=k)
    assert a.config == b.config and a.metrics == b.metrics


# -- item 5: atomic saves ----------------------------------------------------------------------


def test_interrupted_save_keeps_the_earlier_file(result, tmp_path, monkeypatch):
    path = tmp_path / "res.npz"
    result.save(path)
    before = path.read_bytes()

    def dies_halfway(file, **arrays):  # writes a little, then the process is "killed"
        if isinstance(file, (str, os.PathLike)):
            file = open(file, "wb")
        file.write(b"PK\x03\x04 partial")
        file.flush()
        raise KeyboardInterrupt

    monkeypatch.setattr(np, "savez_compressed", dies_halfway)
    with pytest.raises(KeyboardInterrupt):
        result.save(path, overwrite=True)
    assert path.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["res.npz"]  # no temporary file left


def test_failed_save_to_a_new_path_leaves_nothing(result, tmp_path, monkeypatch):
    def fails(file, **arrays):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(np, "savez_compressed", fails)
    with pytest.raises(OSError):
        result.save(tmp_path / "new.npz")
    assert list(tmp_path.iterdir()) == []


def test_save_syncs_then_renames_in_the_same_directory(result, tmp_path, monkeypatch):
    calls = []
    real_fsync, real_replace = os.fsync, os.replace
    monkeypatch.setattr(os, "fsync", lambda fd: (calls.append("fsync"), real_fsync(fd))[1])
    monkeypatch.setattr(os, "replace", lambda a, b: (calls.append(("replace", os.path.dirname(a), b)),
                                                     real_replace(a, b))[1])
    path = tmp_path / "res.npz"
    path.write_bytes(b"old")
    result.save(path, overwrite=True)
    assert calls[0] == "fsync"
    assert calls[1] == ("replace", str(tmp_path), str(path))
    assert_same(qr.MonteCarloResult.load(path), result)


# -- item 6: exact names, no silent overwrite ----------------------------------------------------


def test_save_refuses_a_name_without_npz(result, tmp_path):
    with pytest.raises(ValueError, match=r"^path: must end in \.npz"):
        result.save(tmp_path / "res.dat")
    assert list(tmp_path.iterdir()) == []  # neither res.dat nor res.dat.npz


def test_save_writes_exactly_the_path_and_returns_it(result, tmp_path):
    path = tmp_path / "res.npz"
    assert result.save(path) == str(path)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["res.npz"]
    assert_same(qr.MonteCarloResult.load(path), result)
    assert_same(qr.MonteCarloResult.load(str(path)), result)


def test_load_reads_a_result_under_any_name(result, tmp_path):
    path = tmp_path / "res.npz"
    result.save(path)
    os.replace(path, tmp_path / "res.dat")  # renamed by hand: still the same result
    assert_same(qr.MonteCarloResult.load(tmp_path / "res.dat"), result)


def test_save_refuses_to_overwrite_unless_asked(result, tmp_path):
    path = tmp_path / "res.npz"
    path.write_bytes(b"precious")
    with pytest.raises(FileExistsError, match=r"^path: .*exists; pass overwrite=True"):
        result.save(path)
    assert path.read_bytes() == b"precious"
    result.save(path, overwrite=True)
    assert_same(qr.MonteCarloResult.load(path), result)


@pytest.mark.parametrize("bad,exc,pattern", [
    (1, TypeError, r"^path: must be a path"),  # a file descriptor is not a path
    (None, TypeError, r"^path: "),
    ("", ValueError, r"^path: must not be empty"),
])
def test_save_and_load_paths_are_checked(result, bad, exc, pattern):
    with pytest.raises(exc, match=pattern):
        result.save(bad)
    with pytest.raises(exc, match=pattern):
        qr.MonteCarloResult.load(bad)


def test_save_into_a_missing_directory_or_onto_a_directory(result, tmp_path):
    with pytest.raises(FileNotFoundError, match=r"^path: the directory .* does not exist"):
        result.save(tmp_path / "nope" / "res.npz")
    (tmp_path / "d.npz").mkdir()
    with pytest.raises(IsADirectoryError, match=r"^path: "):
        result.save(tmp_path / "d.npz", overwrite=True)
    with pytest.raises(TypeError, match=r"^overwrite: "):
        result.save(tmp_path / "x.npz", overwrite="yes")


# -- item 8: every bad file gives FileFormatError naming the file -----------------------------


@pytest.fixture(scope="module")
def good_bytes(result, tmp_path_factory):
    path = tmp_path_factory.mktemp("good") / "res.npz"
    result.save(path)
    return path.read_bytes()


def rewrite(good: bytes, change) -> bytes:
    """The archive with its members passed through ``change(name, data) -> data or None``."""
    src = zipfile.ZipFile(io.BytesIO(good))
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as out:
        for info in src.infolist():
            data = change(info.filename, src.read(info))
            if data is not None:
                out.writestr(info.filename, data)
    return buf.getvalue()


def npy(arr) -> bytes:
    b = io.BytesIO()
    np.lib.format.write_array(b, np.asarray(arr), allow_pickle=True)
    return b.getvalue()


def with_meta(good: bytes, edit) -> bytes:
    def change(name, data):
        if name != "meta.npy":
            return data
        meta = json.loads(str(np.lib.format.read_array(io.BytesIO(data))))
        return npy(np.array(json.dumps(edit(meta))))
    return rewrite(good, change)


def replace_member(good: bytes, member: str, arr) -> bytes:
    return rewrite(good, lambda name, data: npy(arr) if name == member else data)


def huge_header(shape) -> bytes:
    """A .npy whose header declares ``shape`` but that holds 16 bytes of data."""
    b = io.BytesIO()
    np.lib.format.write_array_header_1_0(b, dict(descr="<f8", fortran_order=False, shape=shape))
    return b.getvalue() + b"\0" * 16


BAD_FILES = {
    "empty": lambda g: b"",
    "text named .npz": lambda g: b"runs = 10\nthis is not an archive\n",
    "an .npy": lambda g: npy(np.zeros(10)),
    "truncated to half": lambda g: g[: len(g) // 2],
    "truncated by one byte": lambda g: g[:-1],
    "last 100 bytes lost": lambda g: g[:-100],
    "no meta": lambda g: rewrite(g, lambda n, d: None if n == "meta.npy" else d),
    "no mean": lambda g: rewrite(g, lambda n, d: None if n == "mean.npy" else d),
    "no final (per-run arrays incomplete)": lambda g: rewrite(g, lambda n, d: None if n == "final.npy" else d),
    "mean of the wrong shape": lambda g: replace_member(g, "mean.npy", np.zeros((16, 11))),
    "final for other runs": lambda g: replace_member(g, "final.npy", np.zeros((41, 12))),
    "trajectories of other steps": lambda g: replace_member(g, "trajectories.npy", np.zeros((3, 15, 12))),
    "count as floats": lambda g: replace_member(g, "count.npy", np.zeros(16)),
    "count above runs": lambda g: replace_member(g, "count.npy", np.full(16, 41, dtype=np.int64)),
    "status with other values": lambda g: replace_member(g, "status.npy", np.array(["fine"] * 40)),
    "pickled objects": lambda g: replace_member(g, "t.npy", np.array([object()] * 16, dtype=object)),
    "meta not JSON": lambda g: replace_member(g, "meta.npy", np.array("{not json")),
    "meta a list": lambda g: replace_member(g, "meta.npy", np.array("[1, 2]")),
    "meta an array": lambda g: replace_member(g, "meta.npy", np.zeros(3)),
    "future format": lambda g: with_meta(g, lambda m: {**m, "format": mc_result.FORMAT + 1}),
    "format zero": lambda g: with_meta(g, lambda m: {**m, "format": 0}),
    "format missing": lambda g: with_meta(g, lambda m: {k: v for k, v in m.items() if k != "format"}),
    "format a string": lambda g: with_meta(g, lambda m: {**m, "format": "1"}),
    "version not a string": lambda g: with_meta(g, lambda m: {**m, "quadrs_version": 1}),
    "no config": lambda g: with_meta(g, lambda m: {k: v for k, v in m.items() if k != "config"}),
    "config without runs": lambda g: with_meta(g, lambda m: {**m, "config": {k: v for k, v in m["config"].items()
                                                                              if k != "runs"}}),
    "runs a string": lambda g: with_meta(g, lambda m: {**m, "config": {**m["config"], "runs": "40"}}),
    "runs disagree": lambda g: with_meta(g, lambda m: {**m, "config": {**m["config"], "runs": 41}}),
    "dispersion a list": lambda g: with_meta(g, lambda m: {**m, "config": {**m["config"], "dispersion": []}}),
    "dispersion without kind": lambda g: with_meta(g, lambda m: {**m, "config": {
        **m["config"], "dispersion": {k: v for k, v in m["config"]["dispersion"].items() if k != "kind"}}}),
    "K of the wrong shape": lambda g: with_meta(g, lambda m: {**m, "config": {**m["config"], "K": [[0.0] * 12]}}),
    "reference of other steps": lambda g: with_meta(g, lambda m: {**m, "config": {
        **m["config"], "reference": [[0.0] * 12] * 3}}),
    "initial std short": lambda g: with_meta(g, lambda m: {**m, "config": {
        **m["config"], "initial": {"mean": [0.0] * 12, "std": [0.1]}}}),
    "plant a number": lambda g: with_meta(g, lambda m: {**m, "config": {**m["config"], "plant": 1}}),
    "seed a float": lambda g: with_meta(g, lambda m: {**m, "config": {**m["config"], "seed": 3.0}}),
    "huge declared shape": lambda g: rewrite(g, lambda n, d: huge_header((10**12,)) if n == "t.npy" else d),
    "huge declared final": lambda g: rewrite(g, lambda n, d: huge_header((2**40, 12)) if n == "final.npy" else d),
}


def _with_extra(good: bytes) -> bytes:
    buf = io.BytesIO(good)
    with zipfile.ZipFile(buf, "a") as z:
        z.writestr("evil.npy", npy(np.zeros(2)))
    return buf.getvalue()


BAD_FILES["extra member"] = _with_extra


@pytest.mark.parametrize("case", sorted(BAD_FILES))
def test_bad_file_raises_file_format_error_naming_the_file(case, good_bytes, tmp_path):
    path = tmp_path / "bad.npz"
    path.write_bytes(BAD_FILES[case](good_bytes))
    with pytest.raises(qr.FileFormatError) as info:
        qr.MonteCarloResult.load(path)
    assert str(info.value).startswith(f"path: {path}: "), str(info.value)
    assert isinstance(info.value, ValueError)


def test_every_flipped_byte_is_refused_or_harmless(result, good_bytes, tmp_path):
    # A flipped byte is caught by the zip structure or the CRC; the few bytes nothing checks
    # (time stamps, attributes) leave the result as it was.
    path = tmp_path / "flip.npz"
    positions = sorted(set(range(0, len(good_bytes), max(1, len(good_bytes) // 150))) | {len(good_bytes) - 1})
    refused = 0
    for i in positions:
        data = bytearray(good_bytes)
        data[i] ^= 0x55
        path.write_bytes(bytes(data))
        try:
            got = qr.MonteCarloResult.load(path)
        except qr.FileFormatError as exc:
            assert str(exc).startswith(f"path: {path}: ")
            refused += 1
        else:
            assert_same(got, result)
    assert refused > len(positions) // 2


def test_a_missing_file_is_an_os_error(tmp_path):
    with pytest.raises(FileNotFoundError):
        qr.MonteCarloResult.load(tmp_path / "none.npz")


def test_load_reads_what_save_wrote_with_exact_dtypes(result, tmp_path):
    path = tmp_path / "r.npz"
    result.save(path)
    got = qr.MonteCarloResult.load(path)
    assert_same(got, result)
    assert got.count.dtype == np.int64 and got.status.dtype == result.status.dtype
    assert got.saturated_steps.dtype == np.uint64


def test_a_compact_result_round_trips(tmp_path):
    res = small_study().run(keep=0, keep_final=False)
    path = tmp_path / "c.npz"
    res.save(path)
    assert_same(qr.MonteCarloResult.load(path), res)



# -- item 9: every saved result re-runs to the same bits ----------------------------------------


def explicit_samples(n=40):
    rng = np.random.default_rng(5)
    return {"mass": F450.mass * rng.uniform(0.9, 1.1, n), "x0": rng.normal(0, 0.05, (n, 12))}


@pytest.mark.parametrize("keep_final", [True, False])
@pytest.mark.parametrize("through_file", [False, True])
def test_from_result_with_explicit_samples(keep_final, through_file, tmp_path):
    mc = small_study(runs=None, samples=explicit_samples())
    res = mc.run(keep=2, keep_final=keep_final)
    if through_file:
        res.save(tmp_path / "r.npz")
        res = qr.MonteCarloResult.load(tmp_path / "r.npz")
    again = qr.MonteCarlo.from_result(res).run(keep=2, keep_final=keep_final)
    assert_same(again, res)


def test_from_result_says_why_it_cannot_rerun(tmp_path):
    res = small_study(runs=None, samples=explicit_samples()).run(keep=0, keep_final=False)
    res.samples = {}  # as an older quadrs wrote it
    with pytest.raises(ValueError, match=r"^res: the study was given explicit samples \['mass', 'x0'\]"):
        qr.MonteCarlo.from_result(res)
    with pytest.raises(TypeError, match=r"^res: "):
        qr.MonteCarlo.from_result({"config": {}})


# -- item 10: the caller's arrays are neither changed nor kept ----------------------------------


def test_statespace_leaves_the_callers_arrays_alone():
    A, B, C, D = np.eye(2), np.ones((2, 1)), np.eye(2), np.zeros((2, 1))
    s = qr.StateSpace(A, B, C, D)
    for m in (A, B, C, D):
        assert m.flags.writeable
    A[0, 0] = 5.0
    B[:] = 7.0
    assert s.A[0, 0] == 1.0 and s.B[0, 0] == 1.0
    assert not s.A.flags.writeable  # the system's own copy is read-only


def test_monte_carlo_copies_what_it_keeps():
    m = np.full(40, F450.mass)
    K = qr.LQR().gain(F450, 2e-3)
    ref = np.zeros((15, 4))
    Q, R = qr.default_weights(F450)
    mc = small_study(runs=None, samples={"mass": m}, controller=K, reference=ref)
    lqr = qr.LQR(Q=Q, R=R)
    mc_lqr = small_study(controller=lqr)
    first, first_lqr = mc.run(keep=0), mc_lqr.run(keep=0)
    for arr in (m, K, ref, Q, R):
        assert arr.flags.writeable
        arr *= 2.0
    assert_same(mc.run(keep=0), first)
    assert_same(small_study(controller=lqr).run(keep=0), first_lqr)


def test_trajectories_do_not_share_the_callers_inputs():
    d = qr.model_6dof(F450).discretize(0.01)
    u = np.zeros((5, 4))
    tr = d.simulate(u, np.zeros(12))
    u[:] = 1.0
    assert not np.shares_memory(tr.u, u) and np.all(tr.u == 0)
    F = np.full((5, 4), F450.hover_force)
    nt = qr.NonlinearQuad(F450).simulate(F, dt=0.01)
    F[:] = 0.0
    assert np.all(nt.u == F450.hover_force)


# -- item 13: validation gaps -------------------------------------------------------------------

D6 = qr.model_6dof(F450).discretize(0.01)
NL = qr.NonlinearQuad(F450)
K0 = np.zeros((4, 12))
F450_FIELDS = dict(mass=0.468, arm=0.225, inertia=(4.856e-3, 4.856e-3, 8.801e-3), yaw_coeff=0.038)

GAPS = [
    # numeric strings are not numbers
    ("mass string", lambda: qr.QuadParams(**{**F450_FIELDS, "mass": "1"}), TypeError, "mass"),
    ("inertia strings", lambda: qr.QuadParams(**{**F450_FIELDS, "inertia": ("1e-3", "1e-3", "2e-3")}), TypeError,
     r"inertia\[0\]"),
    ("discretize string", lambda: qr.model_6dof(F450).discretize("0.1"), TypeError, "dt"),
    ("mc dt string", lambda: qr.MonteCarlo(F450, runs=4, dt="0.002"), TypeError, "dt"),
    ("dispersion string", lambda: qr.Dispersion(mass="0.1"), TypeError, r"dispersion\.mass"),
    ("string-dtype x0", lambda: D6.propagate(None, np.array(["0"] * 12), steps=2), TypeError, "x0"),
    ("string-dtype u", lambda: D6.propagate(np.array([["0"] * 4] * 3), np.zeros(12)), TypeError, "u"),
    ("bytes-dtype A", lambda: qr.StateSpace(np.array([[b"1"]]), [[1.0]]), TypeError, "A"),
    ("object strings", lambda: D6.propagate(np.array([[0.0, "1", 0, 0]] * 3, dtype=object), np.zeros(12)),
     TypeError, "u"),
    ("reference strings", lambda: qr.MonteCarlo(F450, runs=4, reference=["0", "0", "0", "0"]), TypeError,
     "reference"),
    ("initial mean string", lambda: qr.InitialState(mean="0"), TypeError, r"initial\.mean"),
    ("p_true strings", lambda: qr.closed_loop(F450, K0, steps=2, p_true={"mass": ["0.5"]}), TypeError,
     r"p_true\['mass'\]"),
    # huge or negative integers are named, not OverflowError
    ("steps 2**64", lambda: D6.propagate(None, np.zeros(12), steps=2**64), ValueError, "steps"),
    ("threads 2**64", lambda: D6.propagate(None, np.zeros(12), steps=1, threads=2**64), ValueError, "threads"),
    ("set_num_threads 2**64", lambda: qr.set_num_threads(2**64), ValueError, "n"),
    ("chunk negative start", lambda: qr.MonteCarlo(F450, runs=10, steps=5).chunk(-1000, 10), ValueError, "start"),
    ("chunk negative count", lambda: qr.MonteCarlo(F450, runs=10, steps=5).chunk(0, -1), ValueError, "count"),
    ("chunk huge count", lambda: qr.MonteCarlo(F450, runs=10, steps=5).chunk(0, 2**64), ValueError, "count"),
    ("mc runs too many to keep", lambda: qr.MonteCarlo(F450, runs=2**62, steps=3).run(keep=0), MemoryError, "runs"),
    ("mc kept runs too long", lambda: qr.MonteCarlo(F450, runs=4, steps=2**60).run(keep=4), MemoryError, "keep"),
    ("dt too large to discretize", lambda: qr.model_6dof(F450).discretize(1e300), ValueError, "dt"),
    ("dt too large for rk4", lambda: qr.model_6dof(F450).simulate(None, np.zeros(12), dt=1e300, steps=2),
     ValueError, "dt"),
    ("mc dt too large", lambda: qr.MonteCarlo(F450, runs=4, dt=1e300), ValueError, "dt"),
    ("mc LQR design fails", lambda: qr.MonteCarlo(F450, runs=4, dt=1e23), ValueError, "controller"),
    ("mc steps 2**64", lambda: qr.MonteCarlo(F450, runs=4, steps=2**64), ValueError, "steps"),
    ("mc keep 2**64", lambda: qr.MonteCarlo(F450, runs=4, steps=2).run(keep=2**64), ValueError, "keep"),
    ("nl steps 2**64", lambda: NL.propagate(np.zeros(4), dt=0.01, steps=2**64), ValueError, "steps"),
    ("closed loop steps 2**64", lambda: qr.closed_loop(F450, K0, steps=2**64), ValueError, "steps"),
    # empty batches: refused everywhere, naming the array that carries the batch
    ("empty u batch", lambda: D6.propagate(np.zeros((0, 5, 4))), ValueError, "u"),
    ("empty F batch", lambda: NL.propagate(np.zeros((0, 5, 4)), dt=0.01), ValueError, "F"),
    ("empty F batch simulate", lambda: NL.simulate(np.zeros((0, 5, 4)), dt=0.01), ValueError, "F"),
    ("empty derivative batch", lambda: NL.derivative(np.zeros((0, 12)), np.zeros(4)), ValueError, "x"),
    ("empty derivative F batch", lambda: NL.derivative(np.zeros(12), np.zeros((0, 4))), ValueError, "F"),
    ("empty bryson", lambda: qr.bryson([], [1.0]), ValueError, "max_state"),
    ("empty samples", lambda: qr.MonteCarlo(F450, samples={"mass": []}), ValueError, r"samples\['mass'\]"),
    ("empty per-run reference", lambda: qr.closed_loop(F450, K0, reference=np.zeros((0, 1, 4)), steps=3),
     ValueError, "reference"),
    ("empty x0 closed loop", lambda: qr.closed_loop(F450, K0, x0=np.zeros((0, 12)), steps=3), ValueError, "x0"),
    ("empty ctrb", lambda: qr.ctrb(np.zeros((0, 0)), np.zeros((0, 1))), ValueError, "A"),
    ("empty fleet list", lambda: qr.closed_loop(F450, K0, p_true=[], steps=3), ValueError, "p_true"),
    ("empty fleet dict", lambda: qr.closed_loop(F450, K0, p_true={"mass": []}, steps=3), ValueError, "p_true"),
    # silent infinities and subnormals
    ("bryson tiny", lambda: qr.bryson([1e-200], [1.0]), ValueError, "max_state"),
    ("bryson huge", lambda: qr.bryson([1.0], [1e200]), ValueError, "max_input"),
    ("mass 1e308", lambda: qr.QuadParams(**{**F450_FIELDS, "mass": 1e308}), ValueError, "mass"),
    ("mass subnormal", lambda: qr.QuadParams(**{**F450_FIELDS, "mass": 1e-310}), ValueError, "mass"),
    ("arm subnormal", lambda: qr.QuadParams(**{**F450_FIELDS, "arm": 5e-324}), ValueError, "arm"),
    ("inertia subnormal", lambda: qr.QuadParams(**{**F450_FIELDS, "inertia": (1e-310, 1e-310, 1e-310)}),
     ValueError, r"inertia\[0\] \(Ix\)"),
    ("weight overflows", lambda: qr.QuadParams(**{**F450_FIELDS, "mass": 100.0}, g=1e307), ValueError, "mass"),
    ("arm over inertia overflows", lambda: qr.QuadParams(**{**F450_FIELDS, "arm": 1e300,
                                                            "inertia": (1e-10, 1e-10, 1e-10)}),
     ValueError, r"inertia\[0\] \(Ix\)"),
    # inertias that no rigid body has
    ("Ix + Iy < Iz", lambda: qr.QuadParams(**{**F450_FIELDS, "inertia": (1e-3, 2e-3, 3.5e-3)}), ValueError,
     "inertia"),
    ("Iy + Iz < Ix", lambda: qr.QuadParams(**{**F450_FIELDS, "inertia": (5e-3, 1e-3, 2e-3)}), ValueError,
     "inertia"),
    ("Ix + Iz < Iy", lambda: qr.QuadParams(**{**F450_FIELDS, "inertia": (1e-3, 5e-3, 2e-3)}), ValueError,
     "inertia"),
    # switches are booleans, names are sequences, long horizons are refused before allocating
    ("closed_loop full array", lambda: qr.closed_loop(F450, K0, steps=2, full=np.zeros(0)), TypeError, "full"),
    ("run keep_final string", lambda: qr.MonteCarlo(F450, runs=4, steps=2).run(keep_final="no"), TypeError,
     "keep_final"),
    ("run progress array", lambda: qr.MonteCarlo(F450, runs=4, steps=2).run(progress=np.ones(2)), TypeError,
     "progress"),
    ("LQR discrete string", lambda: qr.LQR(discrete="yes"), TypeError, "discrete"),
    ("return_status number", lambda: NL.propagate(np.zeros(4), dt=0.01, steps=2, return_status=2), TypeError,
     "return_status"),
    ("states a number", lambda: qr.StateSpace(np.eye(1), np.ones((1, 1)), states=5), TypeError, "states"),
    ("states a string", lambda: qr.StateSpace(np.eye(2), np.ones((2, 1)), states="ab"), TypeError, "states"),
    ("p_true a number", lambda: qr.closed_loop(F450, K0, steps=2, p_true=1.0), TypeError, "p_true"),
    ("validity horizon huge", lambda: qr.validity(F450, [0.1], horizon=1e308), ValueError, "horizon"),
    ("validity dt tiny", lambda: qr.validity(F450, [0.1], horizon=1.0, dt=1e-310), ValueError, "horizon"),
    ("validity horizon 2**64", lambda: qr.validity(F450, [0.1], horizon=2**64), ValueError, "horizon"),
    # paths are paths, never file descriptors
    ("params from fd 1", lambda: qr.QuadParams.from_toml(1), TypeError, "path"),
]


def test_plots_write_exactly_the_path_given(result, tmp_path):
    v = qr.validity(F450, [0.1], horizon=0.05)
    for plot in (result.plot, v.plot):
        for bad, exc in (("noext", ValueError), (str(tmp_path / "x.dat"), ValueError), (1, TypeError)):
            with pytest.raises(exc, match=r"^path: "):
                plot(bad)
    assert list(tmp_path.iterdir()) == []


def test_a_params_file_that_is_not_toml_names_the_path(tmp_path):
    f = tmp_path / "v.toml"
    f.write_text("mass = = 1\n")
    with pytest.raises(ValueError, match=rf"^path: {f} is not valid TOML"):
        qr.QuadParams.from_toml(f)
    f.write_text('preset = "f450"\nmass = "1"\n')
    with pytest.raises(TypeError, match=r"^mass: "):
        qr.QuadParams.from_toml(f)


@pytest.mark.parametrize("name,call,exc,arg", GAPS, ids=[g[0] for g in GAPS])
def test_validation_gap_is_closed(name, call, exc, arg):
    with pytest.raises(exc, match=rf"^{arg}: "):
        call()


def test_scalar_initial_std_broadcasts():
    assert qr.InitialState(std=0.1).std == (0.1,) * 12
    assert qr.InitialState(mean=0.5).mean == (0.5,) * 12


def test_a_flat_plate_is_a_rigid_body():
    p = qr.QuadParams(**{**F450_FIELDS, "inertia": (0.1, 0.2, 0.1 + 0.2)})
    assert p.inertia[2] == 0.1 + 0.2


def test_default_weights_blame_the_vehicle():
    # each field is in range, Bryson's weights for its scale are not
    p = qr.QuadParams(mass=1e-150, arm=1e-150, inertia=(1.0, 1.0, 1.0), yaw_coeff=1e-150, g=1e-150)
    with pytest.raises(ValueError, match=r"^p: Bryson's rule overflows"):
        qr.default_weights(p)


def test_scalars_for_one_dimensional_arguments_still_work():
    Q, R = qr.bryson(0.5, 2.0)
    assert Q.shape == (1, 1) and Q[0, 0] == 4.0 and R[0, 0] == 0.25
