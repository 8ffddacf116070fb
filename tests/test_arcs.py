"""The frequency-arc bound of ||T_jj||_inf (phasesync._arcs): its Laurent form of the
loop against the state space, its bracket against the dense Hamiltonian bracket, and
its use by the certificate for loops above BISECTION_STATES."""

import numpy as np
import pytest

import phasesync._arcs as AR
import phasesync._design as D
from phasesync import Outcome, design, errors
from phasesync._controllers import FIRController
from phasesync._generate import random_network
from phasesync._hinf import hinf_norm
from phasesync._loop import agent_side, component_small_gain_systems
from phasesync._report import report_markdown


def _captured(net, monkeypatch):
    """The arguments of the certificate's first small-gain call on ``net``'s design."""
    calls = []
    orig = D._small_gain

    def wrap(network, side, ctrls, index, eps, gamma, limit=None, channels=None,
             hints=None):
        calls.append((network, side, ctrls, np.asarray(index), eps, channels))
        return orig(network, side, ctrls, index, eps, gamma, limit, channels, hints)

    monkeypatch.setattr(D, "_small_gain", wrap)
    design(net, search=False, simulate_steps=0)
    monkeypatch.setattr(D, "_small_gain", orig)
    network, side, ctrls, index, eps, scale = calls[0]
    _captured.raw = calls[0]
    return network, side, [FIRController(eps * c.taps) for c in ctrls], index, scale


def _state_space(network, side, ctrls, index, j, scale):
    residues = [np.stack(network.residues(w)) for w in network.omegas]
    _, _, (A, B, C, Dm, leak) = next(component_small_gain_systems(
        side, ctrls, index, residues, {j}, scale))
    assert leak < 1e-8
    return A, B, C, Dm


def _response(A, B, C, Dm, theta):
    z = np.exp(1j * theta)
    return C @ np.linalg.solve(z * np.eye(A.shape[0]) - A, B) + Dm


@pytest.mark.parametrize("m, omegas, taps, groups", [
    (2, (0.0, np.pi / 4), 3, 1),
    (3, (0.0, np.pi / 3, 2.0), 2, 3),
    (2, (np.pi, 1.0), 5, 2),
])
def test_laurent_form_is_the_loop_transfer_function(m, omegas, taps, groups):
    # T_jj(e^{j theta}) = -q K W~^{-1} L D equals C (zI - A)^{-1} B + D of the state
    # space (root: persistent modes removed; followers as they are), for other modes, m,
    # tap counts, several controllers and channel scales of the injection and the output
    # (the loop of balanced channels, read in the units as given: diag(e) T diag(d))
    rng = np.random.default_rng(7)
    net = random_network(14, m=m, omegas=omegas, components=3, seed=3)
    side = agent_side(net)
    ctrls = [FIRController(0.05 * rng.standard_normal((taps, m, m))) for _ in range(groups)]
    index = rng.integers(0, groups, net.n)
    scale = (rng.uniform(0.5, 2.0, m), rng.uniform(0.5, 2.0, m))
    for j in range(len(side.components)):
        tf = AR.loop_transfer(side, ctrls, index, j, scale)
        assert (tf.ell is not None) == (j == 0) and tf.n == len(side.components[j]) * m
        A, B, C, Dm = _state_space(net, side, ctrls, index, j, scale)
        for theta in (0.0, 0.37, omegas[1] + 1e-5, 2.9, np.pi):
            try:
                ref = _response(A, B, C, Dm, theta)
            except np.linalg.LinAlgError:  # a persistent pole of a follower's realization
                continue
            got = tf.evaluate(theta)
            assert np.abs(got - ref).max() <= 1e-9 * (1 + np.abs(ref).max())


@pytest.mark.parametrize("seed, m, omegas", [(1, 2, (0.0, np.pi / 4)), (4, 2, (0.0, 1.2)),
                                             (2, 3, (0.0, np.pi / 4))])
def test_arcs_bracket_the_dense_norm(seed, m, omegas, monkeypatch):
    # on designed (stable) loops: a level above the norm is proven with the dense norm
    # inside [lower, level]; a level below it is never proven (the sweep raises it)
    net = random_network(16, m=m, omegas=omegas, components=3, seed=seed)
    network, side, ctrls, index, scale = _captured(net, monkeypatch)
    for j in range(len(side.components)):
        ref = hinf_norm(*_state_space(network, side, ctrls, index, j, scale))
        tf = AR.loop_transfer(side, ctrls, index, j, scale)
        above = AR.hinf_arcs(tf, 3.0 * ref.upper)
        assert above is not None and above.upper == 3.0 * ref.upper
        assert above.method == AR.ARC_METHOD and above.iterations > 1
        assert ref.lower * (1 - 1e-3) <= above.upper
        assert above.lower <= ref.upper * (1 + 1e-9)
        assert 0.0 <= above.frequency <= np.pi
        below = AR.hinf_arcs(tf, 0.5 * ref.lower)
        assert below is not None and below.upper >= ref.lower * (1 - 1e-9)
        assert below.lower <= ref.upper * (1 + 1e-9)


def test_arcs_refuse_bad_levels_and_stop_at_their_limit(monkeypatch):
    net = random_network(9, components=3, seed=2)
    network, side, ctrls, index, scale = _captured(net, monkeypatch)
    tf = AR.loop_transfer(side, ctrls, index, 1, scale)
    for bad in (0.0, -1.0, float("nan")):
        with pytest.raises(errors.PhaseSyncError, match="positive level"):
            AR.hinf_arcs(tf, bad)
    assert AR.hinf_arcs(tf, 1e6, max_centres=3) is None


def test_probe_refined_to_the_peak_near_an_angle(monkeypatch):
    # an angle off a peak of ||T_jj|| by a third of the search's half-width: the refined
    # probe measures the peak (to 1e-6 of the fine grid's maximum), the plain probe less;
    # a level between the two is reached only by the refined probe ([norm, inf] there)
    # (1.5 times the designed gain: a resonance of width 0.013 rad at theta = 2.137)
    net = random_network(12, components=3, seed=2)
    network, side, ctrls, index, scale = _captured(net, monkeypatch)
    tf = AR.loop_transfer(side, [FIRController(1.5 * c.taps) for c in ctrls], index, 0,
                          scale)

    def norm(t):
        return np.linalg.svd(tf.evaluate(t), compute_uv=False)[0] / (1 + AR.INVERSE_ROUNDING)

    coarse = np.linspace(0.05, np.pi - 0.05, 300)
    t0 = coarse[int(np.argmax([norm(t) for t in coarse]))]
    fine = np.linspace(t0 - 0.02, t0 + 0.02, 801)
    vals = np.array([norm(t) for t in fine])
    peak, t_peak = vals.max(), fine[int(np.argmax(vals))]
    w = AR.PEAK_WIDTH
    start = t_peak + w / 3
    assert norm(start) < peak * (1 - 1e-3)  # the peak is sharper than the offset
    big = 10 * peak
    hb, lower, where = AR.probe(tf, big, (start,), width=w)
    assert hb is None and lower >= peak * (1 - 1e-6) and abs(where - t_peak) < w / 3
    plain = AR.probe(tf, big, (start,))
    assert plain[0] is None and plain[1] == pytest.approx(norm(start), rel=1e-12)
    level = 0.5 * (peak + norm(start)) / (1 - AR.LEVEL_BAND)
    assert AR.probe(tf, level, (start,))[0] is None
    hb, lower, where = AR.probe(tf, level, (start,), width=w)
    assert hb is not None and hb.upper == np.inf and hb.lower == lower
    assert level * (1 - AR.LEVEL_BAND) <= lower <= peak * (1 + 1e-9)


def test_sweep_measures_the_peak_ahead_and_stops_sooner(monkeypatch):
    # the resonance of the probe test (peak 49.3 at theta = 2.137) and a level just below
    # it: the sweep fails in either case ([lower, inf], lower at the level), but with the
    # peak ahead measured once the norm passes PEEK_FRACTION of the level it stops in
    # fewer centres than when it creeps there arc by arc; a level above the peak is
    # proven with or without the peeks, and holds every norm measured
    net = random_network(12, components=3, seed=2)
    network, side, ctrls, index, scale = _captured(net, monkeypatch)
    tf = AR.loop_transfer(side, [FIRController(1.5 * c.taps) for c in ctrls], index, 0,
                          scale)
    grid = np.linspace(0.0, np.pi, 4001)
    peak = max(np.linalg.svd(tf.evaluate(t), compute_uv=False)[0] for t in grid)
    level = 0.9 * peak
    peeking = AR.hinf_arcs(tf, level, probes=())
    above = AR.hinf_arcs(tf, 1.5 * peak, probes=())
    monkeypatch.setattr(AR, "PEEK_FRACTION", np.inf)
    creeping = AR.hinf_arcs(tf, level, probes=())
    again = AR.hinf_arcs(tf, 1.5 * peak, probes=())
    assert above.upper == again.upper == 1.5 * peak
    for hb in (peeking, creeping):
        assert hb.upper == np.inf and level * (1 - AR.LEVEL_BAND) <= hb.lower <= above.upper
    assert peeking.iterations < creeping.iterations
    assert peak * (1 - 1e-3) <= above.lower <= above.upper


def test_inverse_norms_are_upper_bounds_and_close(monkeypatch):
    # the Cholesky-checked norms of W~^{-1} and W~^{-1} W~': never below the SVD's,
    # within 10 % of them; the sparse Grams and the derivative are those of the dense W~
    import scipy.linalg as sla

    net = random_network(12, components=3, seed=5)
    network, side, ctrls, index, scale = _captured(net, monkeypatch)
    for j in range(3):
        tf = AR.loop_transfer(side, ctrls, index, j, scale)
        for theta in (0.0, 0.01, 0.8, 3.0):
            W, _ = tf._at(theta)
            np.testing.assert_allclose(tf.gram(theta), W.conj().T @ W, atol=1e-12)
            np.testing.assert_allclose(tf.gram(theta, outer=True), W @ W.conj().T,
                                       atol=1e-12)
            h = 1e-6
            fd = (tf._at(theta + h)[0] - tf._at(theta - h)[0]) / (2 * h)
            dW = tf._sparse(theta, derivative=True).toarray()
            assert np.abs(dW - fd).max() <= 1e-6 * (1 + np.abs(fd).max())
            X = np.linalg.inv(W)
            nX, nM, _ = AR._inverse_norms(tf, theta, sla.lu_factor(W), (None, None),
                                          tf._sparse(theta), tf._sparse(theta, True))
            exact_X, exact_M = np.linalg.norm(X, 2), np.linalg.norm(X @ dW, 2)
            assert exact_X <= nX <= 1.1 * exact_X
            assert exact_M <= nM <= 1.1 * exact_M


def test_large_loops_are_certified_by_frequency_arcs(monkeypatch):
    # loops above BISECTION_STATES: arcs at LEVEL_FRACTION / gamma_j, the same verdict as
    # the bisection and the level as the proven upper end, no state space built
    net = random_network(12, components=3, seed=1)
    full = design(net, search=False, simulate_steps=50)
    monkeypatch.setattr(D, "BISECTION_STATES", 0)
    monkeypatch.setattr(D, "component_small_gain_systems",
                        lambda *a, **k: iter(()) if not a[4] else pytest.fail("built"))
    arcs = design(net, search=False, simulate_steps=50)
    a, b = full.certificate.small_gain, arcs.certificate.small_gain
    assert a.holds and b.holds and arcs.outcome is Outcome.CERTIFIED
    for s, t in zip(a.per_component, b.per_component, strict=True):
        if t.hinf is None:
            continue
        assert t.hinf.method == AR.ARC_METHOD
        assert t.bound == pytest.approx(D.LEVEL_FRACTION)
        assert s.hinf.lower * (1 - 1e-9) <= t.hinf.upper
        assert t.hinf.lower <= s.hinf.upper * (1 + 1e-9)
    assert arcs.radius == pytest.approx(full.radius, abs=1e-12)
    assert "arcs: the upper end is the level proven" in report_markdown(arcs, {})


def test_arcs_that_reach_the_level_stop_and_the_gain_is_lowered(monkeypatch):
    # a level below the loop's norm: the sweep stops at a measured norm within its band
    # ([lower, inf]); the small gain is undecided, and the certificate lowers the gain;
    # with gain bounds ten times 1 / ||T_jj|| as well (the sweep stops at the first
    # centre that reaches the level: a failure, not the norm)
    net = random_network(12, components=3, seed=1)
    network, side, ctrls, index, scale = _captured(net, monkeypatch)
    _, _, raw, _, eps, _ = _captured.raw
    refs = [hinf_norm(*_state_space(network, side, ctrls, index, j, scale))
            for j in range(3)]
    gamma = D._gamma(network)
    monkeypatch.setattr(D, "BISECTION_STATES", 0)
    monkeypatch.setattr(D, "LEVEL_FRACTION", 0.5 * gamma * max(r.lower for r in refs))
    hints: dict = {}
    sg = D._small_gain(network, side, raw, index, eps, gamma, None, scale, hints)
    top = max(sg.per_component, key=lambda t: t.bound)
    level = D.LEVEL_FRACTION / gamma
    # the failing angle is kept and measured first next time: it decides, no arc at all
    assert hints[top.component] == [top.hinf.frequency]
    monkeypatch.setattr(D, "sweep", lambda *a, **k: pytest.fail("swept"))
    again = D._small_gain(network, side, raw, index, eps, gamma, None, scale, hints)
    (first,) = again.per_component
    assert first.component in hints and first.hinf.iterations == 0
    assert first.hinf.upper == np.inf and again.holds is not True
    assert "another gain" in again.reason and D._lowering_helps(again)
    monkeypatch.undo()
    monkeypatch.setattr(D, "BISECTION_STATES", 0)
    monkeypatch.setattr(D, "LEVEL_FRACTION", 0.5 * gamma * max(r.lower for r in refs))
    assert top.hinf.upper == np.inf and level * (1 - AR.LEVEL_BAND) <= top.hinf.lower
    assert top.hinf.lower <= refs[top.component].upper * (1 + 1e-9)
    assert sg.holds is None and "frequency-arc test" in sg.reason
    assert D._lowering_helps(sg)
    lowered = design(net, search=False, simulate_steps=0, throw=False)
    cert = lowered.certificate
    assert cert.lowered_from is not None or cert.halvings > 0
    strong = 10.0 / min(r.lower for r in refs)
    monkeypatch.setattr(D, "_gammas", lambda net: np.full(net.n, strong))
    monkeypatch.setattr(D, "LEVEL_FRACTION", 0.999)
    failed = D._small_gain(network, side, raw, index, eps, strong, None, scale)
    assert failed.holds is not True and D._lowering_helps(failed)
    assert all(t.hinf.upper == np.inf for t in failed.per_component)


def test_component_sweeps_on_threads_give_the_serial_brackets(monkeypatch):
    # one sweep per idle core: the same brackets bit for bit as one after another, and
    # the process's BLAS limit as it was before
    from threadpoolctl import threadpool_info

    net = random_network(15, components=3, seed=4)
    monkeypatch.setattr(D, "BISECTION_STATES", 0)
    before = [i["num_threads"] for i in threadpool_info()]
    runs = {}
    for threads in (1, 2):
        monkeypatch.setattr(D, "threads_now", lambda t=threads: t)
        d = design(net, search=False, simulate_steps=0)
        runs[threads] = [(t.hinf.lower, t.hinf.upper, t.hinf.iterations)
                         for t in d.certificate.small_gain.per_component]
    assert runs[1] == runs[2] and len(runs[1]) == 3
    assert [i["num_threads"] for i in threadpool_info()] == before


@pytest.mark.slow
def test_arcs_agree_with_the_bisection_at_the_benchmark_scale():
    # N = 150 (components of 500 loop states: the arcs by default): the same verdict and
    # radius as with the Hamiltonian bisection, each bracket holding the other's ends
    net = random_network(150, components=3, seed=1)
    arcs = design(net, search=False, simulate_steps=0)
    mp = pytest.MonkeyPatch()
    mp.setattr(D, "BISECTION_STATES", 10**6)
    try:
        ham = design(net, search=False, simulate_steps=0)
    finally:
        mp.undo()
    a, h = arcs.certificate.small_gain, ham.certificate.small_gain
    assert a.holds and h.holds and arcs.radius == pytest.approx(ham.radius, abs=1e-12)
    for s, t in zip(h.per_component, a.per_component, strict=True):
        assert t.hinf.method == AR.ARC_METHOD and t.states > 400
        assert s.hinf.lower * (1 - 1e-9) <= t.hinf.upper
        assert t.hinf.lower <= s.hinf.upper * (1 + 1e-9)


def test_screened_gain_search_sweeps_only_where_it_ends(monkeypatch):
    # the gain lowered for the small gain: the lower gains are screened at the peaks near
    # the frequencies where arc tests failed, and a full test (a sweep per component)
    # runs only where the screened halvings and bisection end. The gain kept holds its
    # full test; the last gain the search excluded, one bisection step or less above,
    # fails a full test run from scratch (no hints); the search that tests every gain in
    # full keeps a gain within a step of it, with more sweeps
    net = random_network(12, components=3, seed=1)
    network, side, ctrls, index, scale = _captured(net, monkeypatch)
    refs = [hinf_norm(*_state_space(network, side, ctrls, index, j, scale))
            for j in range(3)]
    gamma = D._gamma(network)
    monkeypatch.setattr(D, "BISECTION_STATES", 0)
    monkeypatch.setattr(D, "LEVEL_FRACTION", 0.5 * gamma * max(r.lower for r in refs))
    orig, orig_sweep = D._small_gain, D.sweep
    calls, sweeps = [], []

    def wrap(*a, **k):
        out = orig(*a, **k)
        calls.append((a, bool(k.get("screen")), out))
        return out

    monkeypatch.setattr(D, "_small_gain", wrap)
    monkeypatch.setattr(D, "sweep", lambda *a, **k: sweeps.append(a[1]) or orig_sweep(*a, **k))
    cert = design(net, search=False, simulate_steps=0, throw=False).certificate
    assert cert.screened and cert.small_gain.holds and "screened" in cert.reason
    assert cert.lowered_from is not None and cert.eps < cert.lowered_from
    assert cert.radius.radius < 1
    full = [(a, out) for a, screen, out in calls if not screen]
    kept, eps0 = full[-1][0][4], full[0][0][4]  # the design's units
    assert full[-1][1].holds and kept / eps0 == pytest.approx(cert.eps / cert.lowered_from)
    assert all(not out.holds for _, out in full[:-1])
    step = 2 ** (1 / 2 ** D.BISECT_STEPS)
    excluded = [a for a, _, out in calls if out is not None and not out.holds
                and kept < a[4] <= kept * step * (1 + 1e-12)]
    assert excluded
    a = excluded[0]
    fresh = orig(*a[:7], a[7] if len(a) > 7 else None)  # no hints: a sweep from scratch
    assert not fresh.holds
    screened_sweeps = len(sweeps)
    sweeps.clear()
    monkeypatch.setattr(D, "_screened_gain", lambda *a, **k: None)
    classic = design(net, search=False, simulate_steps=0, throw=False).certificate
    assert not classic.screened and classic.small_gain.holds
    assert cert.eps / step ** 2 <= classic.eps <= cert.eps * step ** 2
    assert screened_sweeps < len(sweeps)


def test_hamiltonian_components_are_screened_at_their_level(monkeypatch):
    # loops bounded by the Hamiltonian bracket (12 agents: 40 states per component),
    # their gain bounds raised so that the fastest gain fails (gamma_j ||T_jj|| = 1.5):
    # the lower gains are screened by one Hamiltonian test at 1 / gamma_j per component
    # (a tenth of a bracket at 400 states), and the full brackets run only where the
    # search ends; the search that brackets every gain keeps a gain within a bisection
    # step, with three times the brackets (a 120-agent network: certify 69 -> 34 s)
    from phasesync import _hinf

    net = random_network(12, components=3, seed=1)
    network, side, ctrls, index, scale = _captured(net, monkeypatch)
    refs = [hinf_norm(*_state_space(network, side, ctrls, index, j, scale))
            for j in range(3)]
    orig_gammas = D._gammas
    top = D._gamma(network) * max(r.upper for r in refs)
    monkeypatch.setattr(D, "_gammas", lambda nw: orig_gammas(nw) * (1.5 / top))
    brackets, levels = [], []
    monkeypatch.setattr(D, "hinf_norm", lambda *a, **k: brackets.append(1) or
                        _hinf.hinf_norm(*a, **k))
    monkeypatch.setattr(D, "hinf_below", lambda *a, **k: levels.append(1) or
                        _hinf.hinf_below(*a, **k))
    cert = design(net, search=False, simulate_steps=0, throw=False).certificate
    assert cert.screened and cert.small_gain.holds and cert.small_gain.bound < 1
    assert cert.lowered_from is not None and cert.eps < cert.lowered_from
    assert all(t.hinf.method != D.ARC_METHOD for t in cert.small_gain.per_component)
    assert levels and len(brackets) == 6     # the fastest gain's three, the kept gain's
    screened = len(brackets)
    brackets.clear()
    monkeypatch.setattr(D, "_screened_gain", lambda *a, **k: None)
    classic = design(net, search=False, simulate_steps=0, throw=False).certificate
    assert not classic.screened and classic.small_gain.holds
    step = 2 ** (1 / 2 ** D.BISECT_STEPS)
    assert cert.eps / step <= classic.eps <= cert.eps * step
    assert len(brackets) >= 2 * screened
