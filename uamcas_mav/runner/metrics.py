"""A flight's figures from its ground truth and the daemon's events (``uamcas run`` in lockstep and on a
real stack alike): route, delays, the continuous CPA inside each interval between truth samples, the
envelopes entered, hover time, energy; and ``run.json``, what ``uamcas plot`` reads beside them."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from sim_vehicles.placement import reference_track
from uamcas_mav.geo.cpa import cpa
from uamcas_mav.islands import Islands
from uamcas_mav.islands.configurations import Envelope
from uamcas_mav.runner.inprocess import energy_kwh
from uamcas_mav.scenario import Scenario

SITL_DT_S = 0.05  # the SITL's physics step in ``uamcas run``: the reference flight is flown at the same step


def metrics(
    islands: Islands,
    scenario: Scenario,
    configuration: str,
    cas: bool,
    seed: int,
    samples: list[dict[str, Any]],
    events: list[dict[str, Any]],
) -> dict[str, Any]:
    geo = islands.geography
    env = islands.configurations[configuration].envelope
    t = np.array([s["t_s"] for s in samples])
    own = np.array([s["own"] for s in samples])
    landed = np.array([s["landed"] for s in samples])
    airborne = np.flatnonzero(~landed)
    result: dict[str, Any] = {
        "scenario": scenario.name,
        "configuration": configuration,
        "cas": cas,
        "mode": "mavlink",
        "seed": seed,
        "events": events,
    }
    depart = next((e for e in events if e["action"].startswith("DepartOnRoute")), None)
    postponed = any(e["action"] == "Postpone" for e in events)
    route = depart["route"] if depart else (None if cas else scenario.route)
    result["route"] = route
    result["ground_delay_s"] = None if postponed else depart["ground_delay_s"] if depart else 0.0
    if airborne.size == 0:
        result.update(
            destination=None,
            flight_time_s=None,
            air_delay_s=None,
            total_delay_s=None,
            cpa_m=None,
            cpa_horizontal_m=None,
            cpa_vertical_m=None,
            cpa_time_s=None,
            collision=False,
            warning_entered=False,
            hover_time_s=0.0,
            energy_kwh=None,
            path_length_m=0.0,
        )
        return result
    takeoff, touchdown = t[airborne[0] - 1] if airborne[0] > 0 else t[0], t[min(airborne[-1] + 1, len(t) - 1)]
    flight = float(touchdown - takeoff) if landed[-1] else None
    end_xy = own[-1, :2]
    d = np.hypot(geo.vertiport_xy_m[:, 0] - end_xy[0], geo.vertiport_xy_m[:, 1] - end_xy[1])
    destination = list(geo.vertiports)[int(np.argmin(d))] if landed[-1] and d.min() < 100.0 else None
    reference = reference_track(islands, route, configuration, SITL_DT_S)[0] if route else math.nan
    air_delay = None if flight is None else flight - reference
    result.update(
        destination=destination,
        flight_time_s=flight,
        air_delay_s=air_delay,
        total_delay_s=None
        if air_delay is None or result["ground_delay_s"] is None
        else result["ground_delay_s"] + air_delay,
    )
    # CPA from truth: the continuous CPA inside each interval between samples.
    intr = np.array([s["intruders"] for s in samples])  # (samples, n, 3)
    best, collision, warning = truth_cpa(t, own, intr, env)
    has = math.isfinite(best[0])
    step = np.diff(own[airborne[0] : airborne[-1] + 2], axis=0)
    horiz_speed = np.hypot(step[:, 0], step[:, 1]) / np.diff(t[airborne[0] : airborne[-1] + 2])
    vert_speed = np.abs(step[:, 2]) / np.diff(t[airborne[0] : airborne[-1] + 2])
    hover = float(((horiz_speed < 1.0) & (vert_speed < 0.5)).sum() * np.median(np.diff(t)))
    vertical = float((horiz_speed < 1.0).sum() * np.median(np.diff(t)))
    result.update(
        cpa_m=best[0] if has else None,
        cpa_horizontal_m=best[1] if has else None,
        cpa_vertical_m=best[2] if has else None,
        cpa_time_s=best[3] if has else None,
        collision=collision,
        warning_entered=warning,
        hover_time_s=hover,
        energy_kwh=energy_kwh(islands, configuration, vertical, result["flight_time_s"]),
        path_length_m=float(np.linalg.norm(step, axis=1).sum()),
    )
    return result


#: intervals between truth samples whose CPAs are taken at once (x intruders x 3 floats a few arrays each)
CPA_CHUNK = 2048


def truth_cpa(
    t: np.ndarray, own: np.ndarray, intr: np.ndarray, env: Envelope, chunk: int = CPA_CHUNK
) -> tuple[tuple[float, float, float, float], bool, bool]:
    """The continuous CPA inside each interval between truth samples, every intruder: the closest (distance,
    horizontal, vertical, time; the first interval and intruder that reach it), and whether any came inside
    the collision or the warning envelope. An intruder not in the sky at either end of an interval (NaN
    truth, as ``uamcas emit`` logs before it appears) has no CPA in it. Intervals at once, in chunks: the
    same arithmetic element by element as one interval at a time."""
    best = (math.inf, math.inf, math.inf, math.nan)
    collision = warning = False
    if intr.ndim != 3 or not intr.shape[1]:
        return best, collision, warning
    n = intr.shape[1]
    for a in range(0, len(t) - 1, chunk):
        b = min(a + chunk, len(t) - 1)
        dt = t[a + 1 : b + 1] - t[a:b]
        keep = dt > 0  # the touch-down sample can share the last sensor sample's time
        rel = intr[a:b] - own[a:b, None, :]
        relv = (intr[a + 1 : b + 1] - own[a + 1 : b + 1, None, :] - rel) / np.where(keep, dt, 1.0)[:, None, None]
        ok = (np.isfinite(rel).all(axis=2) & np.isfinite(relv).all(axis=2) & keep[:, None]).ravel()
        horizon = np.repeat(dt, n)
        c = cpa(np.where(ok[:, None], rel.reshape(-1, 3), 1e12), np.where(ok[:, None], relv.reshape(-1, 3), 0.0),
                horizon)  # fmt: skip
        dist = np.where(ok, c.distance_m, math.inf)  # an interval with no intruder in the sky has no CPA
        i = int(np.argmin(dist))
        if dist[i] < best[0]:
            k = a + i // n
            best = (float(c.distance_m[i]), float(c.horizontal_m[i]), float(c.vertical_m[i]), float(t[k] + c.t_s[i]))
        h, v = c.horizontal_m, c.vertical_m
        collision |= bool(((h <= env.collision_m) & (v <= env.collision_half_height_m)).any())  # (1e12 m: never)
        warning |= bool(((h <= env.warning_m) & (v <= env.warning_half_height_m)).any())
    return best, collision, warning


def write_run_json(work: Path, scenario_path: Path, name: str, configuration: str, cas: bool,
                   result: dict[str, Any]) -> None:  # fmt: skip
    """What ``uamcas plot`` needs beside the truth and the events: which flight this was, and its figures."""
    meta = {"scenario": str(scenario_path), "scenario_name": name, "configuration": configuration, "cas": cas,
            "result": result}  # fmt: skip
    (work / "run.json").write_text(json.dumps(meta, indent=1, default=str) + "\n")
