"""The candidate buffer's layout and the guard against kernels cached with another one."""
from types import SimpleNamespace

import numpy as np
from numba import njit

from l2s.core import boxes, geometry, outcomes
from l2s.planner import buffers, checks, collision, footprint, generation
from l2s.planner.buffers import FIELDS, kernel_stamp, refresh_if_stale
from l2s.planner.checks import check_limits
from l2s.planner.config import PlannerConfig
from l2s.planner.scenes import scene


class _RecordingCache:
    def __init__(self):
        self.flushed = 0

    def flush(self):
        self.flushed += 1


_STAMP_NOW = (1, 2)        # what a module's _layout compiles in (changed by the test)


def _elsewhere(a):
    return a


_elsewhere.__module__ = "another.module"


def test_a_kernel_compiled_with_another_stamp_has_its_cache_emptied():
    """A module whose compiled stamp differs from the one it expects gets its own kernels'
    caches flushed (not those of kernels it imported from another module), and its stamp
    function compiled again, so that it returns the stamp the kernels are now built with."""
    global _STAMP_NOW
    layout = njit(lambda: _STAMP_NOW)
    kernel = njit(lambda a: a + 1)
    imported = njit(_elsewhere)
    kernel._cache, imported._cache = _RecordingCache(), _RecordingCache()
    namespace = {"__name__": kernel.py_func.__module__, "kernel": kernel,
                 "imported": imported, "not_a_kernel": object(), "_layout": layout}
    assert refresh_if_stale(namespace, layout, (1, 2)) is False
    assert kernel._cache.flushed == 0
    _STAMP_NOW = (3, 4)            # the source changed; the compiled stamp has not
    assert layout() == (1, 2)
    assert refresh_if_stale(namespace, layout, (3, 4)) is True
    assert kernel._cache.flushed == 1 and imported._cache.flushed == 0
    assert layout() == (3, 4)
    assert refresh_if_stale(namespace, layout, (3, 4)) is False


def test_the_guarded_kernels_have_a_cache_that_can_be_emptied():
    """The guard reaches numba's own cache objects (a numba that renamed them would make
    the import fail, not the guard do nothing)."""
    for kernel in (checks._check_serial, checks._classify, generation._generate_serial,
                   collision._screen_serial, footprint._shift_serial):
        assert callable(kernel._cache.flush)


def test_the_stamp_follows_the_source_of_the_modules_a_kernel_uses(tmp_path):
    """One digest per module whose layout, compiled functions or constants a kernel uses: a
    changed source (buffers.py's FIELDS, geometry's lookups edited) gives another stamp."""
    source = tmp_path / "helpers.py"
    source.write_text("def lerp(a, b, f):\n    return a + f * (b - a)\n")
    module = SimpleNamespace(__file__=str(source))
    before = kernel_stamp(module)
    assert len(before) == 1 and 0 <= before[0] < 2 ** 63
    assert kernel_stamp(module) == before
    source.write_text("def lerp(a, b, f):\n    return b - (1 - f) * (b - a)\n")
    assert kernel_stamp(module) != before
    assert kernel_stamp(buffers, module) == kernel_stamp(buffers) + kernel_stamp(module)


def test_the_buffer_keeps_only_what_the_later_stages_read():
    """s_dot and the accelerations are checked inside the generation kernel and not kept;
    the four modules whose kernels read the buffer carry a stamp of the buffer's module and
    of the modules whose compiled code or constants they use."""
    assert FIELDS == ("s", "d", "x", "y", "cos", "sin", "v", "kappa", "one_m_kd", "kappa_ref",
                      "cos_rel", "sin_rel")
    assert generation._STAMP == kernel_stamp(buffers, geometry)
    assert checks._STAMP == kernel_stamp(buffers, geometry, outcomes)
    assert collision._STAMP == kernel_stamp(buffers, boxes)
    assert footprint._STAMP == kernel_stamp(buffers)


def test_generated_candidates_fill_every_kept_field():
    """Every row of the buffer is written for every step (no slot left uninitialised), and a
    candidate within the car's limits holds the kinematics of its trajectory."""
    problem = scene("curve4")
    cfg = PlannerConfig()
    t = generation.time_grid(cfg.horizon, cfg.dt)
    goals = np.array([[0.0, 8.0, 1.0], [1.5, 3.0, 0.5], [-2.0, 14.0, 1.5]])
    out = np.full((len(FIELDS), 3, t.shape[0]), np.nan)
    limits = check_limits(problem.path, cfg.vehicle, cfg.min_speed_for_curvature, cfg.dt)
    ego = np.array(problem.ego.as_tuple())
    buf, _, kinematic = generation.generate(problem.path, ego, goals, t, problem.desired_speed,
                                            limits, out=out)
    assert np.isfinite(buf).all()
    assert not kinematic[0] and kinematic[1]          # both paths of the kernel ran
    traj = generation.trajectory(problem.path, ego, goals[0], t)
    for row, name in ((buffers.S, "s"), (buffers.D, "d"), (buffers.X, "x"), (buffers.Y, "y"),
                      (buffers.V, "v"), (buffers.KAPPA, "kappa")):
        np.testing.assert_allclose(buf[row, 0], traj[name], rtol=0, atol=1e-9, err_msg=name)
    np.testing.assert_allclose(np.arctan2(buf[buffers.SIN, 0], buf[buffers.COS, 0]),
                               np.angle(np.exp(1j * traj["psi"])), atol=1e-9)
