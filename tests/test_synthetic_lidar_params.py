"""Review of the synthetic_lidar node: its `frames` (0 = forever) took -1 and published nothing, exiting 0
(lidar_sim refuses a negative `frames` since the 20th sessions' probes), and `n_points:=-5` was a numpy
traceback from the first publish instead of the one line a bad node parameter gives (README, "Faults").
Fixed: both refused with ParamError before the node starts."""

import pytest

from runtime.params import ParamError


class _Reached(Exception):
    pass


@pytest.mark.parametrize("params", [{"frames": -1}, {"n_points": -5}])
def test_bad_count_parameters_are_refused_before_the_node_starts(monkeypatch, params):
    import nodes.synthetic as syn

    def no_node(*a, **k):
        raise _Reached("the parameters were accepted: the node was created")
    monkeypatch.setattr(syn, "Node", no_node)
    with pytest.raises(ParamError):
        syn.lidar_main(dict(params), {}, "synthetic_lidar", lambda: True)
