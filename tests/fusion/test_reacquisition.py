"""GNSS re-admission after a gap (oins.fusion.reacquisition): a filter whose coast went wrong
inside a small covariance takes the satellites back; without the rule it refuses them."""

from __future__ import annotations

import pytest

from oins.fusion.filter_config import FilterConfig
from oins.testing import fly_filter_stages

SEEDS = (3, 4, 5, 6, 7, 8)
BACK_S = 245.0  # the receiver re-acquires about 5 s after the jammer stops at 240 s


def _outage(demo_scenario, **filter_keys):
    """The demo without camera and radar altimeter, GNSS jammed from 60 s to 240 s."""
    from oins.sensors.gnss.config import GnssJammingFault

    jam = GnssJammingFault(kind="gnss_jamming", start_s=60.0, end_s=240.0, js_start_db=60.0, js_end_db=60.0)
    return demo_scenario.model_copy(update={
        "filter": FilterConfig(**filter_keys), "terrain": None, "camera": None, "radar_altimeter": None,
        "vision": None, "faults": [jam]})


@pytest.fixture(scope="module")
def runs(demo_scenario, tmp_path_factory):
    """The filter's IMU process noise 1000x too small: after the 3-minute coast it is tens to
    hundreds of metres off with a covariance that says less. Rule on and off, seeds SEEDS, to
    17 s after the satellites return."""
    out = {}
    for on in (True, False):
        sc = _outage(demo_scenario, process_noise_scale=0.001, reacquisition=on)
        first = None
        for s in SEEDS:
            ctx = fly_filter_stages(sc, tmp_path_factory.mktemp(f"reacq{int(on)}s{s}"), s, 262.0, first)
            first = first or ctx
            out[on, s] = ctx
    return out


def _after(ctx):
    """(pseudorange rows used from 5 s after the return on, final horizontal error m, events)."""
    res = ctx.products["filter"]
    late = res.solution.t_s >= BACK_S + 5.0
    rows = (ctx.out_dir / "integrity.csv").read_text().splitlines()[1:]
    return int(res.n_used[late, 0].sum()), ctx.metrics["filter"]["horizontal_error_m"]["final"], rows


def test_gnss_is_readmitted_after_a_gap_when_the_coast_went_wrong(runs):
    refused = 0
    for s in SEEDS:
        used_on, e_on, ev_on = _after(runs[True, s])
        used_off, e_off, _ = _after(runs[False, s])
        refused += used_off == 0
        # with the rule: every seed takes the satellites back and is on them at the end
        assert used_on >= 12 * 10 and e_on < 5.0, (s, used_on, e_on, ev_on)
        # it fires only right after the return, never in the nominal first minute
        fired = [float(r.split(",")[0]) for r in ev_on if ",filter_diverged," in r]
        assert all(BACK_S <= t <= BACK_S + 10.0 for t in fired), ev_on
    # without it the gate (or the spoofing monitor) refuses the returning satellites to the
    # end in some seeds (2 of these 6, 200 m off): the failure the rule is for
    assert refused >= 1, refused


def test_the_rule_never_fires_on_a_consistent_coast(demo_scenario, tmp_path):
    """The same outage with the filter's own (right) process noise: its covariance covers the
    coast, the returning pseudoranges pass the tests, and nothing is re-opened."""
    sc = _outage(demo_scenario)
    first = None
    for s in SEEDS[:3]:
        ctx = fly_filter_stages(sc, tmp_path / f"s{s}", s, 262.0, first)
        first = first or ctx
        used, e, ev = _after(ctx)
        assert not any(",filter_diverged," in r or ",spoofing," in r for r in ev), ev
        assert used >= 12 * 10 and e < 5.0, (s, used, e)
