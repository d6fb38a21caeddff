"""``composite``: a sum of sea models (e.g. current + wind + waves).

``sea.params.parts = [{kind = "current", params = {...}}, {kind = "waves", params = {...}}, ...]``:
forces add; currents add (a current model's nu_c plus another's).  Part i draws from its own
streams (``sea-<kind>`` for the first part of a kind, ``sea-<kind>-<i>`` after), so a part's
numbers do not depend on the other parts.
"""

from __future__ import annotations

from dataclasses import dataclass

from ...config.fields import opt
from ...errors import ConfigError
from .base import SEA_MODELS, SeaModel


@dataclass(frozen=True)
class CompositeParams:
    """The parts summed."""

    parts: list = opt([], "[{kind = NAME, params = {...}}, ...]: the sea models summed.")

    def check(self, key: str) -> None:
        """Cross-field checks, naming ``key``: at least one part, each {kind, params}."""
        if not self.parts:
            raise ConfigError(f"{key}.parts: expected at least one part {{kind = NAME, params = {{...}}}}")
        for i, part in enumerate(self.parts):
            if not isinstance(part, dict) or "kind" not in part or set(part) - {"kind", "params"}:
                raise ConfigError(f"{key}.parts[{i}]: expected a table {{kind = NAME, params = {{...}}}}, "
                                  f"got {part!r}")
            if part["kind"] in ("composite", "paper"):
                raise ConfigError(f"{key}.parts[{i}].kind: {part['kind']!r} is not allowed in a composite; "
                                  "allowed: " + ", ".join(repr(n) for n in SEA_MODELS.names()
                                                         if n not in ("composite", "paper")))
            SEA_MODELS.get(part["kind"]).parse(part.get("params", {}), f"{key}.parts[{i}].params")


@SEA_MODELS.register("composite")
class Composite(SeaModel):
    """Sum of the parts' forces and currents."""

    Params = CompositeParams

    def __init__(self, params=None, stream=None, vessel: str = "cybership2"):
        super().__init__(params, stream, vessel)
        self.models, seen = [], {}
        for i, part in enumerate(self.params.parts):
            cls = SEA_MODELS.get(part["kind"])
            n = seen.get(part["kind"], 0)
            seen[part["kind"]] = n + 1
            name = f"sea-{part['kind']}" + (f"-{i}" if n else "")
            self.models.append(cls(cls.parse(part.get("params", {}), f"sea.params.parts[{i}].params"), name,
                                   vessel=vessel))
        self.record_fields = {k: v for m in self.models for k, v in m.record_fields.items()}

    def reset(self, batch, steps, h, seed, episode, dtype, device):
        """Draw every part's sea for the episode."""
        for m in self.models:
            m.reset(batch, steps, h, seed, episode, dtype, device)

    def force(self, k, eta, nu):
        """tau_env: (B, 3), the sum of the parts' forces at step k."""
        out = self.models[0].force(k, eta, nu)
        for m in self.models[1:]:
            out = out + m.force(k, eta, nu)
        return out

    def current(self, k, eta):
        """nu_c: (B, 3), the sum of the parts' currents at step k."""
        out = self.models[0].current(k, eta)
        for m in self.models[1:]:
            out = out + m.current(k, eta)
        return out

    def record(self, k):
        """Every part's recorded fields at step k."""
        out = {}
        for m in self.models:
            out.update(m.record(k))
        return out
