"""The [[plots]] tables of a sweep file: their keys and kinds, checked when the sweep loads."""

from __future__ import annotations

from ..errors import ConfigError

PLOT_KINDS = ("auto", "bars", "lines", "heatmap", "scatter")
PLOT_KEYS = ("kind", "x", "y", "color", "metrics", "label", "log_x", "title", "name", "where")


def check_plot_spec(p: dict, where: str) -> None:
    """Check one ``[[plots]]`` table ``p`` (keys, kind), errors naming ``where``."""
    unknown = [k for k in p if k not in PLOT_KEYS]
    if unknown:
        raise ConfigError(f"{where}: unknown key {unknown[0]!r}; allowed keys: " + ", ".join(PLOT_KEYS))
    kind = p.get("kind", "auto")
    if kind not in PLOT_KINDS:
        raise ConfigError(f"{where}.kind: {kind!r} is not allowed; allowed values: "
                          + ", ".join(repr(k) for k in PLOT_KINDS))
    need = {"scatter": ("x", "y"), "bars": ("x",), "lines": ("x",), "heatmap": ("x", "y")}.get(kind, ())
    for k in need:
        if not isinstance(p.get(k), str):
            raise ConfigError(f"{where}.{k}: required for kind {kind!r} (a "
                              + ("metric name" if kind == "scatter" else "result column") + ")")
    if "metrics" in p and (not isinstance(p["metrics"], list) or not all(isinstance(m, str) for m in p["metrics"])):
        raise ConfigError(f"{where}.metrics: expected a list of metric names")
    if "where" in p and not isinstance(p["where"], dict):
        raise ConfigError(f"{where}.where: expected a table {{column = value}} selecting the cells plotted")
