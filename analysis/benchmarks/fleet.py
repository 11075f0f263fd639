"""A fleet of N independent copies of a system (draw_m by default) as one system file: the scaling
scenario of the benchmark (bench.py's ``scaling``) and of the parallel loop's tests.

    path = fleet_system(16, tmp_dir)                   # 16 draw_m arms, FMI 2.0, serial
    path = fleet_system(16, tmp_dir, threads=2, fmi_version=3)

Copy k's instances are named ``a<k>_<name>`` (one copy keeps the original names, so a fleet of one
is the system itself); its connections, recorded variables and order follow. No connection crosses
copies, so at every communication point the copies are independent tasks of the compiled loop
(cosim/model/schedule.py's independent_tasks). With ``fmi_version = 3`` every FMU is its FMI 3.0
build (fmus/fmi3/<Model>.fmu), the same model computing the same numbers.
"""

from __future__ import annotations

import json
import re
import tomllib
from pathlib import Path

from cosim.locations import SYSTEMS_DIR

_BARE_KEY = re.compile(r"[A-Za-z0-9_-]+")


def _toml_value(v) -> str:
    """A value as TOML text: strings, booleans, numbers, arrays and inline tables (what system files use)."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)  # a TOML basic string: JSON's escapes are TOML's
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{_toml_key(k)} = {_toml_value(x)}" for k, x in v.items()) + " }"
    raise TypeError(f"no TOML text for {v!r}")


def _toml_key(k: str) -> str:
    return k if _BARE_KEY.fullmatch(k) else json.dumps(k)


def toml_text(raw: dict) -> str:
    """A system description (tomllib's dict of a system file) as a system file's text."""
    lines = [f"{_toml_key(k)} = {_toml_value(v)}" for k, v in raw.items() if not isinstance(v, (dict, list))]
    lines += [f"{_toml_key(k)} = {_toml_value(v)}" for k, v in raw.items() if isinstance(v, list) and not _tables(v)]
    for k, v in raw.items():
        if isinstance(v, dict):
            lines += ["", f"[{k}]", *(f"{_toml_key(f)} = {_toml_value(x)}" for f, x in v.items())]
        elif _tables(v):
            for row in v:
                lines += ["", f"[[{k}]]", *(f"{_toml_key(f)} = {_toml_value(x)}" for f, x in row.items())]
    return "\n".join(lines) + "\n"


def _tables(v) -> bool:
    return isinstance(v, list) and bool(v) and all(isinstance(x, dict) for x in v)


def fleet_description(raw: dict, n: int, *, fmi_version: int = 2, threads: int = 1) -> dict:
    """``n`` copies of the system ``raw`` (a system file's dict), no connection between them."""
    if n < 1:
        raise ValueError(f"a fleet of {n} systems")

    def renamed(k: int, endpoint: str) -> str:  # "sup.q_ref[1]" -> "a3_sup.q_ref[1]"
        return endpoint if n == 1 else f"a{k}_{endpoint}"

    out = {key: v for key, v in raw.items() if key not in ("fmu", "instance", "connection", "record", "order", "run")}
    out["name"] = raw.get("name", "system") if n == 1 else f"{raw.get('name', 'system')}_x{n}"
    out["description"] = f"{n} independent copies of {raw.get('name', 'the system')}"
    out["fmu"] = [{**f, "path": f"fmi3/{f['path']}" if fmi_version == 3 else f["path"]} for f in raw.get("fmu", [])]
    out["instance"] = [{**i, "name": renamed(k, i["name"])} for k in range(n) for i in raw["instance"]]
    out["connection"] = [
        {"from": renamed(k, c["from"]), "to": renamed(k, c["to"])} for k in range(n) for c in raw.get("connection", [])
    ]
    if "order" in raw:
        out["order"] = [renamed(k, name) for k in range(n) for name in raw["order"]]
    if "record" in raw:
        record = dict(raw["record"])
        if "variables" in record:
            record["variables"] = [renamed(k, v) for k in range(n) for v in record["variables"]]
        out["record"] = record
    out["run"] = {**raw.get("run", {}), "threads": threads}
    return out


def fleet_system(
    n: int, into: Path, *, base: str = "draw_m", fmi_version: int = 2, threads: int = 1, stop_time: float | None = None
) -> Path:
    """The system file of ``n`` independent copies of ``base`` (a system of cosim/mrobot/systems/ whose
    FMUs are named by bare file names), written into the folder ``into``."""
    with open(SYSTEMS_DIR / f"{base}.toml", "rb") as f:
        raw = tomllib.load(f)
    if stop_time is not None:
        raw["stop_time"] = stop_time
    into = Path(into)
    into.mkdir(parents=True, exist_ok=True)
    path = into / f"{base}_x{n}_fmi{fmi_version}_t{threads}.toml"
    path.write_text(toml_text(fleet_description(raw, n, fmi_version=fmi_version, threads=threads)))
    return path
