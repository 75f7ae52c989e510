"""Deterministic results: a quasi-3-D run with every threaded loop active (earth pressure,
periodic copies, ghost walls) is bit-identical run to run and for 1 or 2 threads
(sums are gathered per target particle in a fixed neighbour order, so no reduction
order depends on the thread count)."""
import numpy as np

from dasph import engine
from dasph.config import build_scene
from dasph.solver import Simulation


def run(threads):
    sc = build_scene({
        "scene": {"dims": 2, "t_end": 1.0},
        "material": {"rheology": "voellmy", "phi_bed": [20.0], "xi": 200.0, "earth_pressure": True,
                     "phi_int": 30.0},
        "topography": {"seg_length": [100.0], "seg_slope": [25.0], "s_start": -50.0, "channel_end": 20.0,
                       "channel_width": 2.0},
        "release": {"s_min": -5.0, "s_max": 0.0, "y_min": -1.0, "y_max": 1.0, "depth": 0.5, "spacing": 0.022},
        "boundaries": {"back_wall": True, "periodic_sides": True},
        "numerics": {"B": 4.0, "threads": threads},
    })
    engine.set_threads(threads)
    sim = Simulation(sc)
    for _ in range(8):
        sim.step()
    return sim


def test_quasi_3d_run_is_bit_identical_run_to_run_and_for_one_or_two_threads():
    a, b, c = run(1), run(2), run(2)
    engine.set_threads(0)
    assert a.p.n_fluid > 20000  # above the threshold where the point-wise loops run threaded
    for other in (b, c):
        assert other.kernel.hs == a.kernel.hs
        for name in ("x", "y", "u", "v", "h", "kx", "ky", "vol"):
            np.testing.assert_array_equal(getattr(a.p, name), getattr(other.p, name))
