"""Work a scene does not need is skipped, with the same result as the full computation
(issue: model only what a scene needs).

* frictionless scenes (ks = 0 or mu = 0 everywhere, no spin): no tangential law, no rotation
  (Simulation.shear_active -> kernels' ``shear``/``rotation`` flags);
* rolling resistance off: its kernels are not called (tests/test_rolling.py checks that the
  rolling stiffness then changes nothing).
"""

from __future__ import annotations

import numpy as np
import pytest

from biaxcli.engine import Simulation
from test_engine import KN, hex_box, shake, state_arrays


def _frictionless(ks: float, mu: float, force_full: bool) -> Simulation:
    p, w, _ = hex_box(spread=0.02, seed=7, ks=ks, mu=mu, wall_mu=mu)
    shake(p, seed=17)
    p.omega[:] = 0.0
    w.velocity[w.index("top")] = (0.0, -0.05)
    sim = Simulation(p, w, local_damping=0.3, viscous_damping=0.05)
    if force_full:
        sim.shear_active = lambda: True
    sim.run(2000)
    return sim


@pytest.mark.parametrize("ks, mu", [(0.0, 0.5), (KN, 0.0), (0.0, 0.0)])
def test_frictionless_shortcut_equals_full_computation(ks, mu):
    fast = _frictionless(ks, mu, force_full=False)
    assert not fast.shear_active()
    full = _frictionless(ks, mu, force_full=True)
    a, b = state_arrays(fast), state_arrays(full)
    for k in a:
        assert np.array_equal(a[k], b[k]), k
    assert np.array_equal(fast.energy, full.energy)
    assert fast.rebuilds == full.rebuilds > 1


def test_friction_or_spin_uses_the_full_law():
    p, w, _ = hex_box(spread=0.02, seed=7, ks=KN, mu=0.5, wall_mu=0.0)
    assert Simulation(p, w).shear_active()
    p, w, _ = hex_box(spread=0.02, seed=7, ks=0.0, mu=0.0, wall_mu=0.0)
    p.omega[3] = 1.0
    assert Simulation(p, w).shear_active()  # a spinning disk keeps turning: rotation integrated
