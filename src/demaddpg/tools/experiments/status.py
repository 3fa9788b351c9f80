"""What a sweep has done: DIR/status.json (the driver's record of every unit's last attempt),
`demaddpg sweep --status DIR` and `demaddpg sweep --list`."""

from __future__ import annotations

import dataclasses
import json
import os
import socket
import time
from dataclasses import dataclass

from demaddpg.tools.experiments.plan import load_units
from demaddpg.tools.experiments.presets import PRESETS
from demaddpg.tools.experiments.units import (
    STATUS, UNIT_STATES, Unit, UnitResult, episodes_done, read_json, shape_problem, training_pace, unit_done,
    unit_running,
)
from demaddpg.training import rundir

def pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


class StatusFile:
    """DIR/status.json: the driver's record of the sweep; only the driver writes it, atomically."""

    def __init__(self, out: str):
        self.path = os.path.join(out, STATUS)
        self.data = read_json(self.path, {"units": dict}) or {"units": {}}
        for unit_id, entry in self.data["units"].items():
            problem = shape_problem(entry, {"attempts": int, "state": str}, f"unit {unit_id!r}")
            if problem:
                raise rundir.RunFileError(f"{self.path} is not what `demaddpg sweep` writes: {problem} (it is the "
                                          "driver's record only: move it aside and rerun the sweep to rebuild it)")

    def save(self) -> None:
        self.data["updated"] = time.time()
        rundir.atomic_write(self.path, json.dumps(self.data, indent=2))

    def begin(self) -> None:
        """Take the sweep over as its driver (ValueError while another driver on this host runs it)."""
        driver = self.data.get("driver")
        if self.driver_alive() and driver["host"] == socket.gethostname() and driver["pid"] != os.getpid():
            raise ValueError(f"another sweep driver (pid {driver['pid']}) is running this sweep; wait for it or stop it")
        self.data.update(active=True, driver={"host": socket.gethostname(), "pid": os.getpid(), "started": time.time()})
        self.save()

    def end(self) -> None:
        self.data["active"] = False
        self.save()

    def record(self, result: UnitResult) -> None:
        entry = self.data["units"].setdefault(result.id, {"attempts": 0})
        entry.update(dataclasses.asdict(result), attempts=entry["attempts"] + 1, finished=time.time())
        self.save()

    def driver_alive(self) -> bool:
        driver = self.data.get("driver")
        if not self.data.get("active") or driver is None:
            return False
        return driver["host"] != socket.gethostname() or pid_alive(driver["pid"])


@dataclass(frozen=True)
class UnitStatus:
    """Where one unit of a sweep stands."""

    unit: Unit
    state: str
    """One of UNIT_STATES."""
    episodes: int
    """Episodes trained so far."""
    total_episodes: int | None
    """Episodes of the whole run (from its resolved config.json; None before it started)."""
    record: dict | None
    """Its entry in status.json (its last attempt), if any."""


def sweep_status(out: str) -> tuple[dict, list[UnitStatus]]:
    """(sweep.json, the state of every unit): done, running (a live process holds its lock), failed (its last
    attempt raised), interrupted (partly trained) or pending."""
    plan, units = load_units(out)
    status = StatusFile(out)
    out_list = []
    for unit in units:
        record = status.data["units"].get(unit.id)
        episodes = episodes_done(unit.run_dir)
        if unit_done(unit):
            state = "done"
        elif unit_running(unit):
            state = "running"
        elif record is not None and record.get("state") == "failed":
            state = "failed"
        elif episodes > 0:
            state = "interrupted"
        else:
            state = "pending"
        saved = read_json(os.path.join(unit.run_dir, rundir.CONFIG))
        config = rundir.config_from_dict(saved) if saved else unit.config
        out_list.append(UnitStatus(unit, state, episodes, config.schedule.episodes, record))
    return plan, out_list


def format_status(out: str) -> str:
    """`demaddpg sweep --status DIR`: a bar over cells, one line per unit, the errors, and the rerun command."""
    from tqdm import tqdm

    plan, statuses = sweep_status(out)
    cells: dict[tuple[str, str], list[str]] = {}
    for s in statuses:
        cells.setdefault((s.unit.scenario, s.unit.variant), []).append(s.state)
    cells_done = sum(all(state == "done" for state in states) for states in cells.values())
    width = max([len(s.unit.id) for s in statuses] + [4])
    lines = [f"sweep {plan['preset']!r} in {out}: {len(cells)} cells, {len(statuses)} units ({plan['layout']} layout)",
             tqdm.format_meter(cells_done, len(cells), 0, ncols=72, prefix="cells done",
                               bar_format="{l_bar}{bar}| {n_fmt}/{total_fmt}"),
             f"  {'unit':{width}s}  {'state':11s} {'episodes':>13s} {'attempts':>8s} {'wall s':>8s} {'left':>8s}"]
    for s in statuses:
        total = "?" if s.total_episodes is None else str(s.total_episodes)
        attempts = s.record["attempts"] if s.record else 0
        wall, left = s.record.get("wall_s") if s.record and s.state != "running" else None, ""
        if s.state in ("running", "interrupted"):  # the run's own training time so far, and the rest at its pace
            wall, pace = training_pace(s.unit.run_dir)
            if pace and s.total_episodes is not None:
                left = duration((s.total_episodes - s.episodes) / pace)
        wall = "" if wall is None else f"{wall:.1f}"
        lines.append(f"  {s.unit.id:{width}s}  {s.state:11s} {f'{s.episodes}/{total}':>13s} {attempts:>8d} {wall:>8s} "
                     f"{left:>8s}")
    counts = {state: sum(s.state == state for s in statuses) for state in UNIT_STATES}
    lines.append("  " + ", ".join(f"{state} {n}" for state, n in counts.items()))
    for s in statuses:
        if s.state == "failed":
            lines.append(f"  failed {s.unit.id}: {s.record['error']} (traceback in {os.path.join(out, STATUS)})")
    if counts["done"] < len(statuses):
        lines.append(f"  to finish or resume: {plan['command']}")
    return "\n".join(lines)


def duration(seconds: float) -> str:
    """`~1h05m`, `~7m`: an estimate, to the minute."""
    minutes = max(1, round(seconds / 60))
    return f"~{minutes // 60}h{minutes % 60:02d}m" if minutes >= 60 else f"~{minutes}m"


def format_presets() -> str:
    """`demaddpg sweep --list`: every preset with its grid."""
    lines = []
    for preset in PRESETS.values():
        cells = len(preset.cell_scenarios()) * len(preset.variants)
        episodes = preset.episodes if preset.episodes is not None else preset.base.schedule.episodes
        if episodes is None:
            pie = not preset.multi_scenario and "pie_in_the_face" in preset.scenarios
            episodes = "20 000" + (" (10 000 on pie_in_the_face)" if pie else "")
        mix = "trained on all at once, evaluated on each" if preset.multi_scenario else "one cell each"
        if preset.evaluate_baselines:
            mix += ", evaluated beside noop, random and greedy"
        lines += [f"{preset.name}: {preset.description}",
                  f"  variants:  {', '.join(v.name for v in preset.variants)}",
                  *([f"  by name:   {', '.join(v.name for v in preset.by_name)} (--variants)"] if preset.by_name else []),
                  f"  scenarios: {', '.join(preset.scenarios)} ({mix})",
                  f"  {cells} cells x {preset.seeds} seeds, episodes: {episodes}", ""]
    return "\n".join(lines).rstrip()


__all__ = ["StatusFile", "UnitStatus", "duration", "format_presets", "format_status", "sweep_status"]
