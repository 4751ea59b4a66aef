"""The robot's rule for a silent world: finished (exit 0) or vanished (exit 3)."""

from hocbf_swarm.agents.host import world_finished


def test_a_world_silent_after_its_last_control_period_had_finished():
    assert world_finished(19.98, 20.0, 0.02)
    assert world_finished(20.0, 20.0, 0.02)


def test_a_world_silent_mid_run_vanished():
    assert not world_finished(4.0, 20.0, 0.02)
    assert not world_finished(19.9, 20.0, 0.02)
