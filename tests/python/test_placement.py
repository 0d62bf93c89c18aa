"""Actuator placement against hand-computed scores, the study's decision rules, brute
force over pairs, the least-squares formula, and the same answers whichever way the work
is split (chunks, blocks, Dask processes)."""

from __future__ import annotations

import numpy as np
import pytest

from avc.placement.attenuation import disagreements, evaluate_sets
from avc.placement.frfset import FrfSet
from avc.placement.scores import (
    DirectCross,
    chunked,
    decide_pairs,
    direct_cross,
    energies,
    modal_spatial,
    pair_scores,
    single_scores,
)


def small_frf() -> FrfSet:
    # 4 frequencies, 2 sensors (one per housing half), 3 candidates; |G| chosen so the
    # energies are round numbers: f[i, n] = |G0|^2 + |G1|^2.
    g = np.zeros((4, 2, 3), dtype=complex)
    mags = {  # candidate: per frequency (|G0|^2, |G1|^2)
        0: [(1, 0), (4, 0), (1, 0), (0, 0)],
        1: [(0, 2), (1, 1), (0, 4), (1, 0)],
        2: [(1, 1), (1, 0), (1, 1), (0, 2)],
    }
    for i, rows in mags.items():
        for n, (a, b) in enumerate(rows):
            g[n, 0, i] = np.sqrt(a) * np.exp(1j * 0.3 * (n + i))
            g[n, 1, i] = np.sqrt(b) * np.exp(-1j * 0.7 * (n + 2 * i))
    return FrfSet(
        np.array([500.0, 1000.0, 1500.0, 2000.0]),
        ("S_clutch", "S_trans"),
        ("clutch", "transverse"),
        ("A", "B", "C"),
        ("clutch", "transverse", "transverse"),
        g,
    )


def test_single_scores_match_hand_computation() -> None:
    frf = small_frf()
    # f: A = [1, 4, 1, 0], B = [2, 2, 4, 1], C = [2, 1, 2, 2]; per-frequency max = [2, 4, 4, 2].
    # M: A = [.5, 1, .25, 0], B = [1, .5, 1, .5], C = [1, .25, .5, 1].
    # beta 0.8 -> modal scores A 1, B 2, C 2. S = sqrt(sum f^2): A sqrt(18), B 5, C sqrt(13).
    result = single_scores(frf, beta=0.8)
    by_name = {c["name"]: c for c in result["candidates"]}
    assert [by_name[n]["modal_score"] for n in "ABC"] == [1, 2, 2]
    assert by_name["A"]["spatial_score"] == pytest.approx(np.sqrt(18))
    assert by_name["B"]["spatial_score"] == pytest.approx(5.0)
    assert by_name["C"]["spatial_hat"] == pytest.approx(np.sqrt(13) / 5.0)
    # Ties on the modal score are broken by the spatial score: B before C.
    assert [c["name"] for c in result["candidates"]] == ["B", "C", "A"]
    assert result["choice"] == "B"
    np.testing.assert_allclose(result["modal_map"][0], [0.5, 1.0, 0.25, 0.0])


def test_frequency_weights_enter_both_scores() -> None:
    frf = small_frf()
    w = np.array([0.0, 0.0, 1.0, 1.0])  # only the upper two frequencies count
    result = single_scores(frf, beta=0.8, weights=w)
    by_name = {c["name"]: c for c in result["candidates"]}
    assert by_name["A"]["modal_score"] == 0 and by_name["B"]["modal_score"] == 1 and by_name["C"]["modal_score"] == 1
    assert by_name["B"]["spatial_score"] == pytest.approx(np.sqrt(16 + 1))


def brute_force_pairs(dc: DirectCross, housing: tuple[str, ...], beta: float) -> dict[str, np.ndarray]:
    h = np.array(housing)
    a_idx, b_idx = np.nonzero(h == "clutch")[0], np.nonzero(h == "transverse")[0]
    fd = np.array([dc.direct[a] + dc.direct[b] for a in a_idx for b in b_idx])
    fc = np.array([dc.cross[a] + dc.cross[b] for a in a_idx for b in b_idx])
    _, md, sd, _ = modal_spatial(fd, beta)
    _, mc, sc, _ = modal_spatial(fc, beta)
    shape = (a_idx.size, b_idx.size)
    return {
        "modal_direct": md.reshape(shape),
        "modal_cross": mc.reshape(shape),
        "s_direct": sd.reshape(shape),
        "s_cross": sc.reshape(shape),
    }


def random_dc(n_candidates: int = 30, n_freqs: int = 700, seed: int = 1) -> tuple[DirectCross, tuple[str, ...]]:
    rng = np.random.default_rng(seed)
    direct = rng.exponential(1.0, (n_candidates, n_freqs)) ** 2
    cross = rng.exponential(0.5, (n_candidates, n_freqs)) ** 2
    housing = tuple("clutch" if i < 12 else "transverse" for i in range(n_candidates))
    return DirectCross(direct, cross), housing


def test_pair_scores_by_additivity_equal_brute_force() -> None:
    dc, housing = random_dc()
    fast = pair_scores(dc, housing, beta=0.8, block=5)
    slow = brute_force_pairs(dc, housing, 0.8)
    for key in slow:
        np.testing.assert_allclose(fast[key], slow[key], rtol=1e-10)


def test_chunked_blocked_and_dask_runs_give_identical_results() -> None:
    from distributed import Client, LocalCluster

    dc, housing = random_dc(seed=2)
    local = pair_scores(dc, housing, block=4)
    with (
        LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster,
        Client(cluster) as client,
    ):
        remote = pair_scores(dc, housing, block=4, executor=client)
    # Same blocks, this process or two worker processes: bit for bit the same.
    for key in local:
        assert np.array_equal(local[key], remote[key]), key
    # Other block sizes: the counts are identical, the spatial sums equal to rounding
    # (the matrix products are tiled differently).
    for block in (1, 64):
        other = pair_scores(dc, housing, block=block)
        assert np.array_equal(local["modal_direct"], other["modal_direct"])
        assert np.array_equal(local["modal_cross"], other["modal_cross"])
        np.testing.assert_allclose(local["s_direct"], other["s_direct"], rtol=1e-12)
        np.testing.assert_allclose(local["s_cross"], other["s_cross"], rtol=1e-12)
    # Frequency chunking of the energies gives the same energies.
    g = np.random.default_rng(3).standard_normal((1000, 4, 6)) + 1j
    assert np.array_equal(energies(chunked(g, 7)), energies(chunked(g, 1000)))


def test_a_pair_with_both_the_highest_direct_and_cross_score_is_rejected() -> None:
    # Clutch candidates 0, 1; transverse 2, 3. Pair (0, 2) is loudest everywhere, direct
    # and cross alike; (1, 3) has a good direct score but little cross talk.
    n = 10
    direct = np.array([np.full(n, 5.0), np.full(n, 3.0), np.full(n, 5.0), np.full(n, 3.5)])
    cross = np.array([np.full(n, 4.0), np.full(n, 0.1), np.full(n, 4.0), np.full(n, 0.2)])
    dc = DirectCross(direct, cross)
    housing = ("clutch", "clutch", "transverse", "transverse")
    names = ("P1", "P2", "P3", "P4")
    result = decide_pairs(names, pair_scores(dc, housing, beta=0.8), n)
    rejected = [r["pair"] for r in result["pairs"] if r["rejected"]]
    assert rejected == [["P1", "P3"]]
    assert result["choice"] != ["P1", "P3"]
    assert "rejected" in result["reason"]


def test_attenuation_ranking_follows_the_least_squares_formula() -> None:
    rng = np.random.default_rng(4)
    k, i = 5, 4
    h = rng.standard_normal((1, k, i)) + 1j * rng.standard_normal((1, k, i))
    frf = FrfSet(
        np.array([1000.0, 3000.0]),
        tuple(f"S{j}" for j in range(k)),
        ("clutch",) * 2 + ("transverse",) * 3,
        ("A", "B", "C", "D"),
        ("clutch", "clutch", "transverse", "transverse"),
        np.repeat(h, 2, axis=0),
    )
    d = (rng.standard_normal(k) + 1j * rng.standard_normal(k))[None]
    rows = evaluate_sets(frf, [2000.0], d, [(0,), (1,), (2,), (3,), (0, 2)], amplitude_limit_v=1e9)
    for row in rows:
        cols = ["ABCD".index(n) for n in row["set"]]
        hc = h[0][:, cols]
        # Normal equations, written out: U = -(H^H H)^-1 H^H d.
        u = -np.linalg.solve(hc.conj().T @ hc, hc.conj().T @ d[0])
        expected = 10 * np.log10(np.sum(np.abs(d[0] + hc @ u) ** 2) / np.sum(np.abs(d[0]) ** 2))
        assert row["reduction_db"] == pytest.approx(expected, abs=1e-9)
        assert row["peak_volts"] == pytest.approx(list(np.abs(u)))
    reductions = [r["reduction_db"] for r in rows]
    assert reductions == sorted(reductions)
    # A voltage limit below the need: the optimum is scaled back and marked infeasible.
    limited = evaluate_sets(frf, [2000.0], d, [(0,)], amplitude_limit_v=1e-3)[0]
    assert not limited["feasible"] and limited["reduction_at_limit_db"] > limited["reduction_db"]


def test_disagreements_are_reported() -> None:
    r = disagreements(["A", "B", "C", "D"], ["C", "B", "A", "D"])
    assert not r["same_choice"] and r["energy_choice"] == "A" and r["attenuation_choice"] == "C"
    assert {m["name"] for m in r["moved_two_or_more"]} == {"A", "C"}


def test_direct_and_cross_split_by_housing() -> None:
    frf = small_frf()
    dc = direct_cross(frf)
    # A (clutch) sees S_clutch directly and S_trans across; B (transverse) the other way round.
    np.testing.assert_allclose(dc.direct[0], [1, 4, 1, 0])
    np.testing.assert_allclose(dc.cross[0], [0, 0, 0, 0])
    np.testing.assert_allclose(dc.direct[1], [2, 1, 4, 0])
    np.testing.assert_allclose(dc.cross[1], [0, 1, 0, 1])


def test_place_commands_on_the_exported_gearbox(tmp_path) -> None:
    import json
    import subprocess
    import sys

    def avc(*args: str) -> subprocess.CompletedProcess:
        return subprocess.run([sys.executable, "-m", "avc.cli", *args], capture_output=True, text=True, check=False)

    frf = tmp_path / "frf.npz"
    assert avc("plant", "export", str(frf)).returncode == 0
    single = avc("place", "single", str(frf), "--json", "--plot", str(tmp_path / "map.png"))
    assert single.returncode == 0, single.stderr
    singles = json.loads(single.stdout)
    assert len(singles["candidates"]) == 11 and singles["choice"] in [c["name"] for c in singles["candidates"]]
    assert (tmp_path / "map.png").stat().st_size > 10000
    pairs = json.loads(avc("place", "pairs", str(frf), "--json").stdout)
    assert len(pairs["pairs"]) == 3 * 8  # clutch x transverse, as in the study
    assert {p for p in pairs["choice"]} <= {"P1", "P2", "P5"} | {f"P{i}" for i in (3, 4, 6, 7, 8, 9, 10, 11)}
    triples = json.loads(avc("place", "pairs", str(frf), "--size", "3", "--json").stdout)
    assert len(triples["sets"][0]["set"]) == 3
    att = avc("place", "attenuation", str(frf), "--tones", "2500", "--json")
    assert att.returncode == 0, att.stderr
    result = json.loads(att.stdout)
    assert len(result["singles"]) == 11 and "compare_with_energy" in result


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    from avc_sim import load_model
    from avc_sim.export import export_frf

    path = tmp_path_factory.mktemp("export") / "frf.npz"
    # The housing alone: the regression figures (1500 Hz, P11 and P2) are its.
    export_frf(load_model("housing-demo"), path)
    return path


def coupled_primary(model, mounted: list[str], points: list[str], freqs: np.ndarray) -> np.ndarray:
    """Sensor volts per newton of the 3rd gear's mesh force at the points, from the
    simulator's coupled state space with `mounted` attached: the independent reference."""
    from avc_sim.plant import continuous_modal, coupled_state_space
    from avc_sim.sensor import SensorChain

    ss = coupled_state_space(model, mounted)
    inputs = [ss.n_actuators + i for i in model.indices(model.bearings)]  # after the voltages
    response = continuous_modal(ss, model.indices(points), inputs).frf(freqs) @ model.gears.bearing_load[2]
    chain = SensorChain()
    return response * (chain.volts_per_m * chain.response(freqs, 20000.0))[:, None]


def test_a_mounted_set_sees_the_disturbance_and_paths_of_the_coupled_plant(exported) -> None:
    from avc.inputs import open_npz
    from avc.placement.mounting import Mounting
    from avc_sim import load_model
    from avc_sim.runner import build_plant

    model = load_model("housing-demo")
    frf = FrfSet.load(exported)
    with open_npz(exported, "an export") as z:
        freqs = z.array("freqs_hz", ndim=1)
        mounting = Mounting.from_npz(z, list(range(len(frf.point_names))))
        bare = z.array("primary", ndim=2, complex_ok=True)
    assert mounting is not None
    k = [138, 322, 552, 897]  # 700, 1500, 2500 and 4000 Hz on the export's grid
    tones = freqs[k]
    names = list(frf.candidate_names)
    for members in (("P11",), ("P1", "P11"), ("P2", "P10"), ("P4", "P5")):
        idx = tuple(names.index(m) for m in members)
        expected = coupled_primary(model, list(members), list(frf.point_names), tones)
        got = mounting.disturbance(list(tones), bare[k], idx, 1.0)
        np.testing.assert_allclose(got, expected, rtol=0, atol=1e-9 * np.abs(expected).max())
        # The paths of the set with all of it mounted: the exact discrete paths of that plant.
        exact = build_plant(model, 20000.0, frf.point_names, members).secondary(tones)
        paths = mounting.secondary(list(tones), frf.at(tones), idx)
        error = np.abs(paths - exact).max(axis=(1, 2)) / np.abs(exact).max(axis=(1, 2))
        # Below 3 kHz within 1 %; at 4 kHz the passive correction's own aliasing (the
        # stack's 10.7 kHz mode) leaves up to 10 %, where the single columns were 2x off.
        assert np.all(error[:3] < 0.01), (members, error)
        assert error[3] < 0.1, (members, error)


def test_place_attenuation_judges_each_candidate_on_the_structure_with_it_mounted(exported, tmp_path) -> None:
    # At 1500 Hz the bare-housing disturbance made P11 need 172 V (infeasible at 60 V) and
    # chose P2 at -4.5 dB; with P11 mounted its disturbance is 9.5 dB lower and the
    # optimum needs 54 V for -17.8 dB re the structure without it.
    import json
    import subprocess
    import sys

    from avc.placement.mounting import KEYS as mounting_keys
    from avc_sim import load_model
    from avc_sim.runner import build_plant

    def attenuation(path) -> dict:
        out = subprocess.run(
            [sys.executable, "-m", "avc.cli", "place", "attenuation", str(path), "--tones", "1500", "--json"],
            capture_output=True, text=True, check=False,
        )  # fmt: skip
        assert out.returncode == 0, out.stderr
        return json.loads(out.stdout)

    model = load_model("housing-demo")
    points = [p for p in FrfSet.load(exported).point_names if p != "EOL"]
    tone = np.array([1500.0])
    d = 3.0 * coupled_primary(model, ["P11"], points, tone)[0]  # the default 3 N
    bare = 3.0 * coupled_primary(model, [], points, tone)[0]
    h = build_plant(model, 20000.0, tuple(points), ("P11",)).secondary(tone)[0]
    u, *_ = np.linalg.lstsq(h, -d, rcond=None)
    expected_db = 10 * np.log10(np.sum(np.abs(d + h @ u) ** 2) / np.sum(np.abs(bare) ** 2))

    result = attenuation(exported)
    assert result["disturbance"].startswith("each set mounted")
    best = result["singles"][0]
    assert best["set"] == ["P11"] and best["feasible"]
    assert best["peak_volts"][0] == pytest.approx(float(np.abs(u[0])), rel=1e-6)
    assert best["peak_volts"][0] == pytest.approx(54.0, abs=1.0)
    assert best["reduction_at_limit_db"] == pytest.approx(expected_db, abs=1e-6)
    assert best["reduction_at_limit_db"] == pytest.approx(-17.8, abs=0.1)
    assert best["mounting_db"] == pytest.approx(-9.5, abs=0.1)

    # An export without the mounting data: the bare housing, said so, and the old answer.
    with np.load(exported) as z:
        keep = {key: z[key] for key in z.files if key not in mounting_keys}
    old = tmp_path / "old.npz"
    np.savez(old, **keep)
    result = attenuation(old)
    assert result["disturbance"].startswith("bare structure")
    by_set = {r["set"][0]: r for r in result["singles"]}
    assert by_set["P11"]["peak_volts"][0] == pytest.approx(172.0, abs=1.0) and not by_set["P11"]["feasible"]
    assert by_set["P2"]["reduction_at_limit_db"] == pytest.approx(-4.5, abs=0.1)
