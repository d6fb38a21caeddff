"""What one episode returns (the runner's and the fused kernel's): arrays, per-ship and aggregate metrics."""

from __future__ import annotations

from dataclasses import dataclass, field

from ..config.schema import RunConfig


@dataclass
class RunResult:
    """One episode's outcome: its config, recorded arrays, per-ship and aggregate metrics, divergences."""

    config: RunConfig
    arrays: dict                        # name -> numpy array (T+1 or T, B, ...)
    per_ship: dict                      # metric name -> (B,)
    aggregate: dict                     # metric name -> summary
    diverged: list = field(default_factory=list)  # [{"ship", "step", "t", "reason"}]
    wall_time: float = 0.0
    extra: dict = field(default_factory=dict)      # controller extras (weights, ...)

    def metrics_json(self) -> dict:
        """The run's part of metrics.json: per-ship and aggregate metrics, divergences, counts, wall time."""
        return {"per_ship": self.per_ship, "aggregate": self.aggregate,
                "diverged": self.diverged, "n_ships": self.config.batch,
                "n_diverged": len(self.diverged), "wall_time_s": self.wall_time}
