"""The [diagnosis] scenario section: defaults, validation errors that name the key."""

from __future__ import annotations

import pytest

from drhc_env.scenarios import ScenarioError, load_scenario


def test_defaults_off_and_shipped_fault_scenarios_on():
    cfg = load_scenario("formation_lti_3")
    assert cfg.diagnosis.mode == "off" and not cfg.diagnosis.enabled
    assert load_scenario("tube_lti_6").diagnosis.mode == "undirected"
    assert load_scenario("tube_hovercraft_6").diagnosis.extra_edges == ((4, 5),)


@pytest.mark.parametrize(
    ("overrides", "match"),
    [
        ({"diagnosis__mode": "psychic"}, r"diagnosis.mode: expected one of \['off'"),
        ({"diagnosis__colour": 1}, r"diagnosis: unknown key\(s\) \['colour'\]"),
        (
            {"diagnosis__extra_edges": [[1, 9]]},
            r"extra_edges: vehicle 9 in \[1, 9\] does not exist",
        ),
        ({"diagnosis__extra_edges": [[2, 2]]}, "extra_edges: self-loop"),
        ({"diagnosis__extra_edges": "1-2"}, "extra_edges: expected a list"),
        ({"diagnosis__extra_edges": [[1, 2.5]]}, "each edge must be"),
        ({"diagnosis__healthy_bytes": -1.0}, "diagnosis.healthy_bytes: expected a value >= 0"),
        ({"diagnosis__signals_use_bandwidth": "yes"}, "signals_use_bandwidth: expected true"),
    ],
)
def test_bad_values_name_the_key(overrides, match):
    with pytest.raises(ScenarioError, match=match):
        load_scenario("formation_lti_3", **overrides)


def test_timeouts_default_to_the_thesis_and_are_checked():
    cfg = load_scenario("formation_lti_3", diagnosis__healthy_timeout_steps=3).diagnosis
    assert (cfg.healthy_timeout_steps, cfg.ack_timeout_steps) == (3, 6)  # there and back
    assert load_scenario("tube_lti_6").diagnosis.ack_timeout_steps == 2
    with pytest.raises(ScenarioError, match=r"ack_timeout_steps: .* expected >= 4, got 3"):
        load_scenario("formation_lti_3", diagnosis__healthy_timeout_steps=3,
                      diagnosis__ack_timeout_steps=3)  # fmt: skip
    with pytest.raises(ScenarioError, match="healthy_timeout_steps: expected an integer >= 1"):
        load_scenario("formation_lti_3", diagnosis__healthy_timeout_steps=0)


def test_mode_list_matches_the_diagnosers():
    from drhc_env.diagnosis import DIAGNOSERS, DIAGNOSIS_MODES

    assert ("off", *DIAGNOSERS) == DIAGNOSIS_MODES
