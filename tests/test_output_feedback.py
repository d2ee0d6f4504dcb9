"""The output-feedback workflow of the demo: LQG design, reduced orders by error bound, loops on nearby plants."""

import numpy as np
import pytest

from descriptorlqr import output_feedback
from descriptorlqr.errors import StabilityError
from descriptorlqr.output_feedback import design_lqg, linear_eigenvalues, loop_runs


@pytest.fixture(scope="module")
def designed(model_factory):
    m = model_factory(500.0)
    regulator = m.sys.lqr(lam=2.0, method="radi")
    full, reduced = design_lqg(m, regulator, error_bounds=(1e-1, 1e-3), orders=(5,))
    return m, regulator, full, reduced


def test_the_design_reduces_to_the_orders_of_the_bounds_and_refuses_unstable_loops(designed, monkeypatch):
    m, regulator, full, reduced = designed
    bal = full.balancing
    assert set(reduced) == {5, bal.order_for(1e-1), bal.order_for(1e-3)}
    assert full.estimator.E.real.max() < 0 and np.array_equal(full.K, regulator.K)
    refused = {r: c for r, c in reduced.items() if isinstance(c, StabilityError)}
    accepted = {r: c for r, c in reduced.items() if not isinstance(c, StabilityError)}
    # the loop reduce_lqg checked with this plant is not searched again
    monkeypatch.setattr(output_feedback, "loop_spectrum", lambda *a, **k: pytest.fail("searched again"))
    print("orders:", {r: ("refused" if r in refused else "stable", round(bal.error_bound(r), 4)) for r in reduced})
    assert 5 in refused and refused[5].result.loop.unstable.size  # too small: the loop with the plant is unstable
    assert bal.order_for(1e-3) in accepted
    for r, comp in accepted.items():
        assert comp.order == r and comp.error_bound <= bal.error_bound(r) and comp.loop.unstable.size == 0
        assert np.array_equal(np.sort_complex(linear_eigenvalues(m, comp)), np.sort_complex(comp.loop.eigenvalues))


def test_loop_runs_give_the_linear_loop_and_the_nonlinear_run(designed, model_factory):
    """The full compensator on its plant and on the plant at Re 550 (the same mesh): the linear loop's rightmost
    eigenvalue (on the design plant that of A − BK or A − LC) and the nonlinear run; a state feedback of another
    size is not applied."""
    m, regulator, full, _ = designed
    plants = {"design": m, "Re 550": model_factory(550.0)}
    rows = loop_runs(plants, {"LQG": full, "K of another size": regulator.K[:, :-1]}, T=1.0, dt=0.02,
                     amplitude=1e-3, progress=None)
    assert [(r.plant, r.controller) for r in rows] == [("design", "LQG"), ("design", "K of another size"),
                                                      ("Re 550", "LQG"), ("Re 550", "K of another size")]
    design, other = rows[0], rows[2]
    separation = max(regulator.E.real.max(), full.estimator.E.real.max())
    print(f"rightmost: design {design.rightmost:.4f} (separation {separation:.4f}), Re 550 {other.rightmost:.4f}")
    assert abs(design.rightmost.real - separation) < 1e-6
    assert other.rightmost.real < 0 and abs(other.rightmost.real - separation) > 1e-4  # another plant, another loop
    assert design.result.t[-1] == 1.0 and np.isfinite(other.y_peak)
    assert np.isnan(rows[1].y_peak) and "another mesh" in rows[1].note


def test_a_small_perturbation_decays_at_the_linear_loops_rate(designed):
    """The nonlinear run of a small perturbation under the full compensator decays, once its transient has passed,
    at the rate of the linear loop's rightmost eigenvalue."""
    m, _, full, _ = designed
    row = loop_runs({"design": m}, {"LQG": full}, T=40.0, dt=0.02, amplitude=1e-4, progress=None)[0]
    print(f"rightmost {row.rightmost:.4f}, fitted decay rate {row.decay_rate:.4f}")
    assert abs(row.decay_rate + row.rightmost.real) < 0.02 * abs(row.rightmost.real)
