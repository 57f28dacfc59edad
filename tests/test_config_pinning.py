"""A run folder keeps meaning what it was trained with when a default changes:
config.json records every env field's value (``env_resolved``) and loading it pins
the ones whose default has moved; folders written before the record are read as
before (today's defaults plus their ``env``); a field added since (`FIELDS_ADDED`)
keeps, in either, the value every run had before it existed."""

from __future__ import annotations

import json

import pytest

from fars_jax.env.racing import make_config, pinned_overrides, resolved_env_items
from fars_jax.ppo.checkpoint import CheckpointError
from fars_jax.ppo.config import PPOConfig
from fars_jax.ppo.run import SweepSpec

SPEC = SweepSpec(
    "hard", ("mamdani",), (5,), PPOConfig(num_envs=8), {"contacts": "analytic"}
)


def _written(spec: SweepSpec) -> dict:
    return json.loads(json.dumps(spec.to_dict()))  # as config.json holds it


def test_config_records_every_env_field_and_round_trips():
    data = _written(SPEC)
    resolved = data["env_resolved"]
    assert resolved["contacts"] == "analytic"
    cfg = make_config()
    assert resolved["vd_progress"] == cfg.weights.vd_progress
    assert resolved["entry_offset"] == cfg.entry_offset
    assert resolved["mass"] == cfg.drone.mass
    assert SweepSpec.from_dict(data) == SPEC  # no default moved: nothing pinned


def test_a_changed_default_is_pinned_to_the_recorded_value():
    data = _written(SPEC)
    # as if the folder had been written when these were the defaults
    data["env_resolved"].update(vd_progress=2.0, miss_ends_episode=1.0)
    loaded = SweepSpec.from_dict(data)
    assert loaded.env_overrides == {
        "contacts": "analytic",
        "vd_progress": 2.0,
        "miss_ends_episode": 1.0,
    }
    cfg = make_config(**loaded.env_overrides)
    assert cfg.weights.vd_progress == 2.0 and cfg.miss_ends_episode == 1.0
    # written again, it records the same values
    assert _written(loaded)["env_resolved"] == data["env_resolved"]


def test_a_folder_without_the_record_reads_as_before():
    data = _written(SPEC)
    del data["env_resolved"]
    assert SweepSpec.from_dict(data).env_overrides == {
        "contacts": "analytic",
        "rules": "paper",  # FIELDS_ADDED: trained before the rule table was a field
        "physics_model": "full",  # and before MJX stepped the drone alone
    }


def test_a_field_added_since_keeps_its_value_from_before():
    """``rules`` became an env field (default "monotone") after folders began
    recording env_resolved; one written before trained with the paper's table."""
    assert make_config().rules == "monotone"
    data = _written(SPEC)
    assert data["env_resolved"]["rules"] == "monotone"
    assert SweepSpec.from_dict(data) == SPEC  # recorded: nothing pinned
    del data["env_resolved"]["rules"]  # as written before the field existed
    loaded = SweepSpec.from_dict(data)
    assert loaded.env_overrides == {"contacts": "analytic", "rules": "paper"}
    # the same for physics_model: a folder from before it stepped the whole model
    del data["env_resolved"]["physics_model"]
    assert SweepSpec.from_dict(data).env_overrides["physics_model"] == "full"
    assert make_config(**loaded.env_overrides).rules == "paper"
    # a user's explicit choice wins over the old value
    data["env"]["rules"] = "monotone"
    assert SweepSpec.from_dict(data).env_overrides["rules"] == "monotone"


def test_a_recorded_field_this_version_lacks_is_a_clear_error():
    data = _written(SPEC)
    data["env_resolved"]["rotor_count"] = 4.0
    with pytest.raises(CheckpointError, match="rotor_count"):
        SweepSpec.from_dict(data)


def test_explicit_overrides_win_over_the_record():
    recorded = resolved_env_items({"vd_progress": 2.0})
    assert pinned_overrides(recorded, {"vd_progress": 8.0}) == {"vd_progress": 8.0}


def test_a_folder_of_the_per_step_defaults_with_vd_mode_potential_still_loads():
    # trained when vd = 5 was the default: the shortcut moved it, and the folder's
    # recorded vd is pinned, so the refusal of a no-op shortcut (check_sweep) does
    # not stop it loading
    data = _written(SPEC)
    data["env"] = {"contacts": "analytic", "vd_mode": "potential"}
    data["env_resolved"].update(vd_mode="potential", vd=5.0, vd_progress=0.0)
    loaded = SweepSpec.from_dict(data)
    cfg = make_config(**loaded.env_overrides)
    w = cfg.weights.for_vd_mode(cfg.vd_mode)
    assert (w.vd, w.vd_potential, w.vd_progress) == (0.0, 5.0, 0.0)
