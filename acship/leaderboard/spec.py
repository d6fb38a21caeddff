"""Leaderboard inputs as data: scenarios (TOML, one a file) and entries (the controllers compared).

A scenario file::

    name = "case1-shifted"
    description = "case 1 with Delta x 2, eq. 53 x 2 and a 20 % heavier ship"
    base = "case1_tdc"           # a packaged preset or a config path (relative to this file): ship, sea, path
    tuned_on = "case1"           # which tuned gains of an entry apply (the case they were tuned on)
    set = ["disturbance.delta_scale=2"]

An entries file holds ``[[entry]]`` tables::

    [[entry]]
    name = "tdc-tuned"
    kind = "tdc"                 # controller.kind; any registered controller
    set = []                     # overrides of this entry, after the scenario's
    plugins = []                 # files registering the controller (e.g. examples/pid_controller.py)
    [entry.tuned]                # tuned_on -> a folder written by acship tune (its tuning.json)
    case1 = "research/leaderboard/tuned/tdc-case1"

A learner trained per case names what its training wrote, by case, instead of (or beside) a tuned
folder::

    [entry.weights]              # tuned_on -> a checkpoint of acship train (.pt or its .npz twin):
    case1 = "research/leaderboard/trained/actdc-case1/final.pt"    # the learning controller starts from it
    [entry.case_set]             # tuned_on -> overrides applied after the tuned ones
    case1 = ['controller.params.checkpoint="research/leaderboard/trained/ppo-case1/model_final.zip"']

An entry whose settings depend on the scenario itself, not only on the case it was tuned on (a
controller told the actuators' envelope on the actuated scenarios), names per-scenario overrides,
applied after every other::

    [entry.scenario_set]         # scenario name -> overrides
    case1-cs2act = ['controller.params={hold = 5, tau_max = [8.11, 2.68, 2.22]}']

An entry is flagged in the table by what it holds for a scenario's ``tuned_on``: *tuned* (a tuned
folder), *trained* (weights or per-case overrides, and no tuned folder), else *untuned* (its defaults).

An entry too costly to run everywhere names the scenarios it runs on (file names of
research/leaderboard/scenarios/; default: every scenario)::

    scenarios = ["case1", "case2"]

On any other scenario its row reads "not run" and the rank counts only the entries run there.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

from ..config import preset_path
from ..config.load import read_toml
from ..errors import ConfigError
from ..tuning.space import EVAL_SEED  # noqa: F401  (re-exported: the held-out seed no tuner may use)

SCENARIO_DIR = Path("research/leaderboard/scenarios")
#: the keys of an [[entry]] table (module docstring)
ENTRY_KEYS = ("name", "kind", "set", "plugins", "tuned", "weights", "case_set", "scenarios", "scenario_set")


@dataclass
class Scenario:
    """A named condition: a base config plus overrides, and the case whose tuned gains apply."""

    name: str
    base: str
    tuned_on: str
    set: list = field(default_factory=list)
    description: str = ""
    source: str = ""


@dataclass
class Entry:
    """A controller on the leaderboard: its kind, overrides, plugins, tuned folders by case."""

    name: str
    kind: str
    set: list = field(default_factory=list)
    plugins: list = field(default_factory=list)
    tuned: dict = field(default_factory=dict)
    weights: dict = field(default_factory=dict)
    case_set: dict = field(default_factory=dict)
    #: the scenario names the entry runs on; None: every scenario
    scenarios: list | None = None
    #: scenario name -> overrides applied after every other (module docstring)
    scenario_set: dict = field(default_factory=dict)

    def runs_on(self, scenario) -> bool:
        """Whether the entry runs on ``scenario`` (a :class:`Scenario`): listed in ``scenarios``, or no list."""
        return self.scenarios is None or scenario.name in self.scenarios

    def tuned_overrides(self, case: str) -> tuple[list, bool]:
        """(the overrides of the tuned folder for ``case``, whether it was tuned)."""
        folder = self.tuned.get(case)
        if folder is None:
            return [], False
        path = Path(folder) / "tuning.json"
        if not path.is_file():
            raise ConfigError(f"entry {self.name!r}: tuned.{case} = {folder!r} holds no tuning.json "
                              "(write one with acship tune)")
        return list(json.loads(path.read_text())["overrides"]), True

    def tuned_elsewhere(self, case: str) -> str:
        """'' when the tuned folder for ``case`` was tuned on that case (its tuning.json's config file name
        starts with it), else that config's name (the table says whose gains the entry runs with)."""
        folder = self.tuned.get(case)
        if folder is None:
            return ""
        path = Path(folder) / "tuning.json"
        cfg = Path(str(json.loads(path.read_text()).get("config", ""))).stem if path.is_file() else ""
        return "" if not cfg or cfg.startswith(case) else cfg

    def status(self, case: str) -> str:
        """'tuned', 'trained' or 'untuned' on a scenario tuned on ``case`` (module docstring)."""
        if case in self.tuned:
            return "tuned"
        return "trained" if case in self.weights or case in self.case_set else "untuned"

    def start_weights(self, case: str) -> Path | None:
        """The checkpoint a learning controller starts from on ``case``, checked to exist; None if none."""
        ck = self.weights.get(case)
        if ck is None:
            return None
        if not Path(ck).is_file():
            raise ConfigError(f"entry {self.name!r}: weights.{case} = {ck!r} does not exist "
                              "(write it with acship train)")
        return Path(ck)


def _strings(where: str, v) -> list:
    if not isinstance(v, list) or not all(isinstance(x, str) for x in v):
        raise ConfigError(f"{where}: expected a list of strings, got {v!r}")
    return v


def scenario_path(name_or_path: str, folder: Path = SCENARIO_DIR) -> Path:
    """A scenario file from a path or a name in ``folder``; a one-line ConfigError if neither exists."""
    p = Path(name_or_path)
    if p.suffix == ".toml" or "/" in name_or_path:
        if not p.is_file():
            raise ConfigError(f"scenario {name_or_path!r} does not exist")
        return p
    p = folder / f"{name_or_path}.toml"
    if not p.is_file():
        known = ", ".join(sorted(x.stem for x in folder.glob("*.toml"))) or "none"
        raise ConfigError(f"scenario {name_or_path!r} does not exist (no {p}); known: {known}")
    return p


def load_scenario(name_or_path: str, folder: Path = SCENARIO_DIR) -> Scenario:
    """A checked scenario."""
    path = scenario_path(name_or_path, folder)
    data, _ = read_toml(path, "scenario")
    allowed = {"name", "base", "tuned_on", "set", "description"}
    for k in data:
        if k not in allowed:
            raise ConfigError(f"{path}: unknown key {k!r}; allowed: {', '.join(sorted(allowed))}")
    for k in ("name", "base", "tuned_on"):
        if not isinstance(data.get(k), str) or not data[k]:
            raise ConfigError(f"{path}: {k}: expected a non-empty string")
    base = data["base"]
    if base.endswith(".toml"):
        b = (path.parent / base)
        if not b.is_file():
            raise ConfigError(f"{path}: base {base!r} does not exist")
        base = str(b)
    else:
        try:
            base = str(preset_path(base))
        except (ConfigError, ValueError, FileNotFoundError) as exc:
            raise ConfigError(f"{path}: base: {exc}") from None
    return Scenario(data["name"], base, data["tuned_on"], _strings(f"{path}: set", data.get("set", [])),
                    str(data.get("description", "")), str(path))


def load_entries(path: str | Path) -> list[Entry]:
    """The checked ``[[entry]]`` list of an entries file."""
    data, _ = read_toml(path, "entries file")
    rows = data.get("entry")
    if not isinstance(rows, list) or not rows:
        raise ConfigError(f"{path}: expected one or more [[entry]] tables")
    out, seen = [], set()
    for i, r in enumerate(rows):
        where = f"{path}: entry[{i}]"
        for k in r:
            if k not in ENTRY_KEYS:
                raise ConfigError(f"{where}: unknown key {k!r}; allowed: {', '.join(sorted(ENTRY_KEYS))}")
        if not isinstance(r.get("name"), str) or not isinstance(r.get("kind"), str):
            raise ConfigError(f"{where}: name and kind must be strings")
        if r["name"] in seen:
            raise ConfigError(f"{where}: name {r['name']!r} repeated")
        seen.add(r["name"])
        tuned = r.get("tuned", {})
        if not isinstance(tuned, dict) or not all(isinstance(v, str) for v in tuned.values()):
            raise ConfigError(f"{where}: tuned: expected a table of case = folder")
        weights = r.get("weights", {})
        if not isinstance(weights, dict) or not all(isinstance(v, str) for v in weights.values()):
            raise ConfigError(f"{where}: weights: expected a table of case = checkpoint file")
        case_set = r.get("case_set", {})
        if not isinstance(case_set, dict):
            raise ConfigError(f"{where}: case_set: expected a table of case = list of overrides")
        case_set = {c: _strings(f"{where}.case_set.{c}", v) for c, v in case_set.items()}
        scenarios = r.get("scenarios")
        if scenarios is not None:
            scenarios = _strings(f"{where}.scenarios", scenarios)
            if not scenarios:
                raise ConfigError(f"{where}.scenarios: expected one or more scenario names (leave the key out "
                                  "to run the entry on every scenario)")
            for name in scenarios:
                try:
                    scenario_path(name)
                except ConfigError as exc:
                    raise ConfigError(f"{where}.scenarios: {exc}") from None
        scenario_set = r.get("scenario_set", {})
        if not isinstance(scenario_set, dict):
            raise ConfigError(f"{where}: scenario_set: expected a table of scenario name = list of overrides")
        for name in scenario_set:
            try:
                scenario_path(name)
            except ConfigError as exc:
                raise ConfigError(f"{where}.scenario_set: {exc}") from None
        scenario_set = {n: _strings(f"{where}.scenario_set.{n}", v) for n, v in scenario_set.items()}
        out.append(Entry(r["name"], r["kind"], _strings(f"{where}.set", r.get("set", [])),
                         _strings(f"{where}.plugins", r.get("plugins", [])), dict(tuned), dict(weights), case_set,
                         scenarios, scenario_set))
    return out
