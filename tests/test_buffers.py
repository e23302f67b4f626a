"""The candidate buffer's layout and the guard against kernels cached with another one."""
from types import SimpleNamespace

import numpy as np
from numba import njit

from l2s.core import boxes, geometry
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


def test_a_kernel_compiled_with_another_stamp_has_its_cache_emptied():
    """A module whose compiled stamp differs from the one it expects gets every kernel's
    cache flushed (and only then), and its stamp function compiled again with the stamp
    the kernels will now be built with."""
    stamp = kernel_stamp(("x", "y"))
    kernel = njit(lambda a: a + 1)
    kernel._cache = cache = _RecordingCache()
    layout = njit(lambda: (buffers.X, buffers.Y))
    namespace = {"kernel": kernel, "not_a_kernel": object(), "layout": layout}
    assert refresh_if_stale(namespace, layout, stamp) is False
    assert cache.flushed == 0
    stale = njit(lambda: (buffers.Y, buffers.X))
    stale.recompile = lambda: recompiled.append(True)
    recompiled = []
    assert refresh_if_stale({**namespace, "layout": stale}, stale, stamp) is True
    assert cache.flushed == 1 and recompiled == [True]


def test_the_stamp_follows_the_layout_and_the_called_modules_source(tmp_path):
    """The buffer rows of the names, then one digest per module whose compiled functions a
    kernel calls: a changed source (geometry's lookups edited) gives another stamp."""
    assert kernel_stamp(("x", "y")) == (buffers.X, buffers.Y)
    source = tmp_path / "helpers.py"
    source.write_text("def lerp(a, b, f):\n    return a + f * (b - a)\n")
    module = SimpleNamespace(__file__=str(source))
    before = kernel_stamp(("x",), (module,))
    assert len(before) == 2 and before[0] == buffers.X and 0 <= before[1] < 2 ** 63
    assert kernel_stamp(("x",), (module,)) == before
    source.write_text("def lerp(a, b, f):\n    return b - (1 - f) * (b - a)\n")
    assert kernel_stamp(("x",), (module,)) != before


def test_the_buffer_keeps_only_what_the_later_stages_read():
    """s_dot and the accelerations are checked inside the generation kernel and not kept;
    every module that reads the buffer in compiled code carries a stamp of what it reads and
    of the modules it calls."""
    assert FIELDS == ("s", "d", "x", "y", "cos", "sin", "v", "kappa", "one_m_kd", "kappa_ref",
                      "cos_rel", "sin_rel")
    assert generation._STAMP[-1] == checks._STAMP[-1] == kernel_stamp((), (geometry,))[0]
    assert collision._STAMP[-1] == kernel_stamp((), (boxes,))[0]
    assert footprint._STAMP == kernel_stamp(("cos", "sin", "x", "y"))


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
