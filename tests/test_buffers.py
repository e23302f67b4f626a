"""The candidate buffer's layout and the guard against kernels cached with another one."""
import numpy as np
from numba import njit

from l2s.planner import buffers, checks, collision, footprint, generation
from l2s.planner.buffers import FIELDS, field_indices, refresh_if_stale
from l2s.planner.checks import check_limits
from l2s.planner.config import PlannerConfig
from l2s.planner.scenes import scene


class _RecordingCache:
    def __init__(self):
        self.flushed = 0

    def flush(self):
        self.flushed += 1


def test_a_kernel_compiled_with_another_layout_has_its_cache_emptied():
    """A module whose compiled indices differ from FIELDS gets every kernel's cache flushed
    (and only then); one that agrees keeps its caches."""
    kernel = njit(lambda a: a + 1)
    kernel._cache = cache = _RecordingCache()
    namespace = {"kernel": kernel, "not_a_kernel": object()}
    names = ("x", "y")
    assert refresh_if_stale(namespace, field_indices(names), names) is False
    assert cache.flushed == 0
    stale = tuple(reversed(field_indices(names)))
    assert refresh_if_stale(namespace, stale, names) is True
    assert cache.flushed == 1


def test_the_buffer_keeps_only_what_the_later_stages_read():
    """s_dot and the accelerations are checked inside the generation kernel and not kept;
    every module that reads the buffer in compiled code guards its cache."""
    assert FIELDS == ("s", "d", "x", "y", "cos", "sin", "v", "kappa", "one_m_kd", "kappa_ref",
                      "cos_rel", "sin_rel")
    assert field_indices(("x", "y")) == (buffers.X, buffers.Y)
    for module in (checks, collision, footprint, generation):
        assert callable(module._layout)


def test_generated_candidates_fill_every_kept_field():
    """Every row of the buffer is written for every step (no slot left uninitialised)."""
    problem = scene("curve4")
    cfg = PlannerConfig()
    t = generation.time_grid(cfg.horizon, cfg.dt)
    goals = np.array([[0.0, 8.0, 1.0], [1.5, 3.0, 0.5], [-2.0, 14.0, 1.5]])
    out = np.full((len(FIELDS), 3, t.shape[0]), np.nan)
    limits = check_limits(problem.path, cfg.vehicle, cfg.min_speed_for_curvature, cfg.dt)
    buf, _, _ = generation.generate(problem.path, np.array(problem.ego.as_tuple()), goals, t,
                                    problem.desired_speed, limits, out=out)
    assert np.isfinite(buf).all()
