"""A plug-in's own test: its controller meets vaisdc-mj's contract."""

from vaisdc_mj.sim.conformance import assert_conforms


def test_pd_theta_conforms():
    """The checks vaisdc-mj's own tests run on its built-in controllers."""
    assert_conforms("pd-theta")
