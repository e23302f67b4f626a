"""Prometheus metrics of the gateway (text format at GET /metrics)."""
from __future__ import annotations

from prometheus_client import CollectorRegistry, Counter, Gauge, Histogram, generate_latest

LATENCY_BUCKETS = (0.001, 0.002, 0.003, 0.005, 0.0075, 0.01, 0.015, 0.025, 0.05, 0.1, 0.25, 1.0)


class Metrics:
    def __init__(self):
        self.registry = CollectorRegistry()
        self.runs = Counter("l2s_runs_total", "Finished runs by outcome", ["outcome"],
                            registry=self.registry)
        self.cycle_latency = Histogram(
            "l2s_cycle_latency_seconds", "Closed-loop cycle time through the services "
            "(observation published -> plan applied)", buckets=LATENCY_BUCKETS,
            registry=self.registry)
        self.planner_runtime = Histogram(
            "l2s_planner_runtime_seconds", "Planner time per cycle", buckets=LATENCY_BUCKETS,
            registry=self.registry)
        self.queue_depth = Gauge("l2s_queue_depth", "Runs accepted and not yet dispatched",
                                 registry=self.registry)
        self.accepted = Counter("l2s_runs_accepted_total", "Runs accepted by the API",
                                registry=self.registry)

    def observe_result(self, body: dict) -> None:
        self.runs.labels(outcome=str(body.get("outcome"))).inc()
        for c in body.get("cycles") or []:
            if "loop_ms" in c:
                self.cycle_latency.observe(float(c["loop_ms"]) / 1e3)
            rt = (c.get("runtime_ms") or {}).get("total")
            if rt is not None:
                self.planner_runtime.observe(float(rt) / 1e3)

    def render(self) -> bytes:
        return generate_latest(self.registry)
