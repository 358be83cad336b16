"""``report.md``: the paper's tables from our campaign, our vectored-thrust figures beside the paper's,
and each of its five findings checked against our numbers.

Everything here is computed from the result rows; nothing is typed in by hand except the paper's
published figures (``data/paper.toml``). A verdict is "agrees" or "differs", with the numbers that
decide it and, where the rows show it, why.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from pathlib import Path
from statistics import mean
from typing import Any

from uamcas_mav.campaign.paper import Paper, load_paper
from uamcas_mav.campaign.results import manoeuvre_sequence
from uamcas_mav.islands import Islands
from uamcas_mav.islands.configurations import CONFIGURATION_NAMES

VT = "vectored_thrust"
PAIRS = ((1, 2), (3, 4), (5, 6), (7, 8), (9, 10))  # predictable vs unpredictable, same geometry


def theoretical_s(islands: Islands, route: str, configuration: str) -> dict[str, float]:
    """The paper's Table 1 method on our geometry: t = d / v per phase (climb, cruise, descent)."""
    geo = islands.geography
    cfg = islands.configurations[configuration]
    r = geo.routes[route]
    dest = geo.vertiports[r.via[-1]]
    descent_m = geo.cruise_altitude_m - (dest.elevation_amsl_m - geo.frame.origin_alt_amsl_m)
    t = {
        "cruise_m": r.length_m,
        "climb_s": geo.cruise_altitude_m / cfg.climb_m_s,
        "cruise_s": r.length_m / cfg.cruise_m_s,
        "descent_m": descent_m,
        "descent_s": descent_m / cfg.descent_m_s,
    }
    t["total_s"] = t["climb_s"] + t["cruise_s"] + t["descent_s"]
    return t


def _fmt(v: float | None, digits: int = 0, unit: str = "") -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "—"
    if math.isinf(v):
        return "∞"
    return f"{v:,.{digits}f}{unit}"


def _table(header: Iterable[str], rows: Iterable[Iterable[Any]]) -> list[str]:
    h = list(header)
    out = ["| " + " | ".join(h) + " |", "|" + "---|" * len(h)]
    out += ["| " + " | ".join(str(c) for c in r) + " |" for r in rows]
    return out


class _Rows:
    """Look-ups into the result rows."""

    def __init__(self, rows: list[dict[str, Any]]) -> None:
        shapes = {_shape(r) for r in rows if r["cas"]}
        self.shape = "concentric" if "concentric" in shapes or not shapes else min(shapes)
        plain = [r for r in rows if r.get("hover_timeout_s") is None]
        self.rows = [r for r in plain if not r["cas"] or _shape(r) == self.shape]
        self.other_shape = [r for r in plain if r["cas"] and _shape(r) != self.shape]
        self.sweep = [r for r in rows if r.get("hover_timeout_s") is not None]
        self.configs = [c for c in CONFIGURATION_NAMES if any(r["configuration"] == c for r in self.rows)]

    def get(self, kind: str, row: int | None, config: str, cas: bool, name: str | None = None) -> dict[str, Any] | None:
        for r in self.rows:
            if r["configuration"] != config or r["cas"] != cas:
                continue
            if name is not None and r["scenario"] == name:
                return r
            if name is None and _kind(r) == kind and _row(r) == row:
                return r
        return None

    def airborne_rows(self) -> list[int]:
        return sorted({n for r in self.rows if _kind(r) == "airborne" and (n := _row(r)) is not None})

    def named(self, kind: str) -> list[str]:
        return sorted({r["scenario"] for r in self.rows if _kind(r) == kind})


def _shape(r: dict[str, Any]) -> str:
    return str(r.get("envelope", "concentric"))


def _kind(r: dict[str, Any]) -> str:
    return str(r.get("kind", "?"))


def _row(r: dict[str, Any]) -> int | None:
    return r.get("spec_row") if _kind(r) == "airborne" else None


def write_report(rows: list[dict[str, Any]], islands: Islands, out: Path, figures: list[str]) -> Path:
    paper = load_paper()
    R = _Rows(rows)
    lines = ["# UAM-CAS validation campaign", ""]
    modes = sorted({r["mode"] for r in rows})
    lines += [
        f"{len(rows)} flights ({', '.join(modes)}): {len(R.named('airborne'))} airborne, {len(R.named('ground'))} "
        f"ground and {len(R.named('reference'))} reference scenarios x {len(R.configs)} configurations x CAS on/off"
        + (f", plus {len(R.sweep)} hover time-out flights" if R.sweep else "")
        + ". Metrics from ground truth (docs/scenarios.md); results.csv and results.json hold every flight.",
        "",
    ]
    lines += _table1(R, islands, paper)
    lines += _table3(R, paper)
    lines += _table4(R)
    lines += _comparison(R, paper)
    lines += _findings(R, paper)
    lines += _energy(R, islands)
    if R.sweep:
        lines += _sweep(R)
    if R.other_shape:
        lines += _shapes(R)
    if figures:
        lines += ["## Figures", ""] + [f"![{f}]({f})" for f in figures] + [""]
    path = out / "report.md"
    path.write_text("\n".join(lines) + "\n")
    return path


def _table1(R: _Rows, islands: Islands, paper: Paper) -> list[str]:
    out = ["## Table 1: theoretical flight times (t = d / v per phase) and simulated reference flights", ""]
    out.append(
        f"Our geometry: route 1 {islands.geography.routes['route1'].length_m / 1000:.1f} km, route 2 "
        f"{islands.geography.routes['route2'].length_m / 1000:.1f} km of cruise (the paper: "
        f"{paper.cruise_m['route1'] / 1000:.0f} and {paper.cruise_m['route2'] / 1000:.0f} km); climb 304.8 m, "
        "descent to the destination's elevation (V2 is 71 m higher than V1, so 233.8 m). The simulated T_S "
        "adds what the phases' ideal times leave out: acceleration, deceleration and turns."
    )
    out.append("")
    rows = []
    for route in ("route1", "route2"):
        for c in R.configs:
            t = theoretical_s(islands, route, c)
            ref = R.get("reference", None, c, False, name=f"reference_{route}") or R.get(
                "reference", None, c, True, name=f"reference_{route}"
            )
            ts = ref["flight_time_s"] if ref else None
            p = paper.total_s[route] if c == VT else None
            rows.append((route, c, _fmt(t["climb_s"], 1), _fmt(t["cruise_s"], 1), _fmt(t["descent_s"], 1),
                         _fmt(t["total_s"], 0), _fmt(p, 0), _fmt(ts, 1)))  # fmt: skip
    out += _table(("route", "configuration", "climb (s)", "cruise (s)", "descent (s)", "theoretical (s)",
                   "paper (s)", "simulated reference T_S (s)"), rows)  # fmt: skip
    return [*out, ""]


def _table3(R: _Rows, paper: Paper) -> list[str]:
    out = ["## Table 3: ground outcomes (strategic, at V1)", ""]
    rows = []
    for name in R.named("ground"):
        per = []
        for c in R.configs:
            r = R.get("ground", None, c, True, name=name)
            per.append("postponed" if r and r["ground_delay_s"] is None else _fmt(r["ground_delay_s"] if r else None))
        r0 = R.get("ground", None, R.configs[0], True, name=name)
        seq = " > ".join(m for m in manoeuvre_sequence(r0["events"]) if m in ("HoldOnGround", "DepartOnRoute",
                                                                               "Postpone")) if r0 else ""  # fmt: skip
        route = (r0 or {}).get("route") or "—"
        rows.append((name, seq, route, *per))
    out += _table(("scenario", "decisions", "route", *(f"D_G {c} (s)" for c in R.configs)), rows)
    outcomes = ", ".join(f"{o} {_fmt(d)} s" for o, d in zip(paper.ground_outcomes, paper.ground_delays_s, strict=True))
    return [*out, "", f"The paper's Table 3: {outcomes}.", ""]


def _table4(R: _Rows) -> list[str]:
    out = ["## Table 4: delays and CPA per airborne scenario and configuration (with CAS)", ""]
    out.append("D_A = T_S minus the reference flight of the route flown (negative: a diversion that ends nearer).")
    out.append("")
    rows = []
    for n in R.airborne_rows():
        for c in R.configs:
            on, off = R.get("airborne", n, c, True), R.get("airborne", n, c, False)
            if on is None:
                continue
            rows.append((n, c, _fmt(on["ground_delay_s"]), _fmt(on["air_delay_s"], 1), _fmt(on["total_delay_s"], 1),
                         _fmt(on["cpa_m"]), _fmt(off["cpa_m"] if off else None), "yes" if on["collision"] else "no",
                         on.get("destination") or "—", _fmt(on["hover_time_s"], 1),
                         " > ".join(m for m in manoeuvre_sequence(on["events"]) if m != "DepartOnRoute")))  # fmt: skip
    out += _table(("row", "configuration", "D_G (s)", "D_A (s)", "D_T (s)", "CPA CAS (m)", "CPA no CAS (m)",
                   "collision", "landed", "hover (s)", "manoeuvres"), rows)  # fmt: skip
    return [*out, ""]


def _comparison(R: _Rows, paper: Paper) -> list[str]:
    if VT not in R.configs:
        return []
    out = ["## Vectored thrust beside the paper (SPEC section 4)", ""]
    rows = []
    for n in R.airborne_rows():
        on, off = R.get("airborne", n, VT, True), R.get("airborne", n, VT, False)
        if on is None:
            continue
        rows.append((n, _fmt(on["air_delay_s"], 1), _fmt(paper.d_a_s[n - 1]), _fmt(on["ground_delay_s"]),
                     _fmt(paper.d_g_max_s[n - 1]), _fmt(on["cpa_m"]), _fmt(off["cpa_m"] if off else None),
                     on.get("destination") or "—", _why_da(on)))  # fmt: skip
    out += _table(("row", "D_A ours (s)", "D_A paper (s)", "D_G ours (s)", "D_G max paper (s)", "CPA CAS (m)",
                   "CPA no CAS (m)", "landed", "why D_A differs (from the events)"), rows)  # fmt: skip
    out += ["", "The paper gives CPA only in its figures (8-10); it is compared in the findings below.", ""]
    return out


def _why_da(r: dict[str, Any]) -> str:
    seq = manoeuvre_sequence(r["events"])
    if r.get("destination") and r["destination"] != "V2":
        return f"diverted to {r['destination']}: the flight ends there, not at V2"
    if "Hover" in seq or "DescendAndHover" in seq:
        return f"hovered {r['hover_time_s']:.0f} s"
    if "TurnTo" in seq or "ParallelOffset" in seq:
        return "detour flown at cruise speed"
    return ""


def _why_not_raised(r: dict[str, Any]) -> str:
    seq = manoeuvre_sequence(r["events"])
    if r["collision"]:
        return "a collision all the same"
    if seq[1:2] == ["Continue"] and "TurnTo" not in seq:
        return "the ownship has right of way and continues: nothing changes"
    return " > ".join(seq[1:]) or "no manoeuvre"


#: CPAs closer than this are the same flight's (a flight that did not manoeuvre differs in the last digits only)
_CPA_SAME_M = 1.0


def _findings(R: _Rows, paper: Paper) -> list[str]:
    out = ["## The paper's five findings, checked", ""]
    rows_n = R.airborne_rows()

    # 1. CAS raises CPA in nearly every scenario.
    raised, total, lower = 0, 0, []
    for n in rows_n:
        for c in R.configs:
            on, off = R.get("airborne", n, c, True), R.get("airborne", n, c, False)
            if on and off and on["cpa_m"] is not None and off["cpa_m"] is not None:
                total += 1
                if on["cpa_m"] > off["cpa_m"] + _CPA_SAME_M:
                    raised += 1
                else:
                    lower.append(f"{n}/{c} ({_why_not_raised(on)})")
    verdict = "agrees" if total and raised >= 0.8 * total else "differs"
    not_in = f"; not in {', '.join(lower)}" if lower else ""
    out.append(f"1. **CAS raises CPA in nearly every scenario** — {verdict}: CPA is higher with CAS in {raised} "
               f"of {total} scenario x configuration pairs{not_in}.")  # fmt: skip

    # 2. Hovering for a drone from the right (rows 1, 2) costs the most air time (vectored thrust).
    if VT in R.configs:
        da = {
            n: r["air_delay_s"]
            for n in rows_n
            if (r := R.get("airborne", n, VT, True)) and r["air_delay_s"] is not None
        }
        top = max(da, key=lambda n: da[n]) if da else None
        right = [n for n in (1, 2) if n in da]
        verdict = "agrees" if top in (1, 2) else "differs"
        detail = ", ".join(f"row {n} {da[n]:.0f} s" for n in sorted(da, key=lambda n: -da[n])[:4])
        why = ""
        if verdict == "differs" and top is not None:
            r = R.get("airborne", top, VT, True)
            why = f"; row {top} costs most ({_why_da(r) or 'its detour'})" if r else ""
            hov = {n: R.get("airborne", n, VT, True)["hover_time_s"] for n in right}  # type: ignore[index]
            why += (
                "; rows 1-2 hover "
                + ", ".join(f"{h:.0f} s" for h in hov.values())
                + " (the paper: 531 and 513 s of D_A)"
            )
        out.append(f"2. **Hovering for a drone from the right (rows 1, 2) costs by far the most air time** — {verdict} "
                   f"(vectored thrust, largest D_A: {detail}{why}).")  # fmt: skip

    # 3. Unpredictable intruders come closer than predictable ones.
    closer, pairs, notes = 0, 0, []
    for a, b in PAIRS:
        for c in R.configs:
            p, u = R.get("airborne", a, c, True), R.get("airborne", b, c, True)
            if p and u and p["cpa_m"] is not None and u["cpa_m"] is not None:
                pairs += 1
                closer += u["cpa_m"] < p["cpa_m"]
                if u["cpa_m"] >= p["cpa_m"]:
                    notes.append(f"{a}/{b} {c}")
    verdict = "agrees" if pairs and closer >= 0.8 * pairs else "differs"
    out.append(f"3. **Unpredictable intruders come closer than predictable ones** — {verdict}: closer in {closer} of "
               f"{pairs} pairs (rows 1/2, 3/4, 5/6, 7/8, 9/10 x configuration)"
               + (f"; not in {', '.join(notes)}" if notes else "") + ".")  # fmt: skip

    # 4. The ground phase dominates total delay.
    dg = [r["ground_delay_s"] for n in R.named("ground") for c in R.configs
          if (r := R.get("ground", None, c, True, name=n)) and r["ground_delay_s"] is not None]  # fmt: skip
    da_all = [r["air_delay_s"] for n in rows_n for c in R.configs
              if (r := R.get("airborne", n, c, True)) and r["air_delay_s"] is not None]  # fmt: skip
    if dg and da_all:
        dg_max, da_mean = max(dg), mean(abs(x) for x in da_all)
        verdict = "agrees" if dg_max > da_mean else "differs"
        out.append(f"4. **The ground phase dominates total delay** — {verdict}: a ground hold costs up to "
                   f"{dg_max:.0f} s (300 s for one hold), the airborne phase {da_mean:.0f} s on average (|D_A| over "
                   f"{len(da_all)} flights with CAS, max {max(da_all):.0f} s).")  # fmt: skip

    # 5. Among configurations, multicopter delays most, tilt-rotor least.
    per = {c: [r["air_delay_s"] for n in rows_n if (r := R.get("airborne", n, c, True)) and r["air_delay_s"] is not None
               and r.get("destination") == "V2"] for c in R.configs}  # fmt: skip
    per = {c: v for c, v in per.items() if v}
    if len(per) >= 2:
        m = {c: mean(v) for c, v in per.items()}
        most, least = max(m, key=lambda c: m[c]), min(m, key=lambda c: m[c])
        verdict = "agrees" if most == "multicopter" and least == "tilt_rotor" else "differs"
        detail = ", ".join(f"{c} {m[c]:.0f} s" for c in sorted(m, key=lambda c: -m[c]))
        out.append(f"5. **Multicopter delays most, tilt-rotor least** — {verdict}: mean D_A of the flights that "
                   f"land at V2 (a diversion's D_A measures a different trip): {detail}.")  # fmt: skip
    return [*out, ""]


def _energy(R: _Rows, islands: Islands) -> list[str]:
    """What hovering costs: each flight's energy proxy against its route's reference flight."""
    if not any(r.get("energy_kwh") is not None for r in R.rows):
        return []
    out = ["## Energy proxy: what the avoidance costs (docs/campaign.md)", ""]
    powers = []
    for c in R.configs:
        cfg = islands.configurations[c]
        if cfg.power is not None:
            hover, cruise = cfg.power.hover_kw(), cfg.power.cruise_kw(cfg.cruise_m_s)
            powers.append(f"{c} hover {hover:,.0f} kW, cruise {cruise:,.0f} kW")
    out += ["Power (momentum theory for hover, L/D for cruise; stated assumptions): " + "; ".join(powers) + ".", ""]
    rows = []
    for n in R.airborne_rows():
        for c in R.configs:
            on = R.get("airborne", n, c, True)
            if on is None or on.get("energy_kwh") is None or on.get("destination") != "V2":
                continue
            ref = R.get("reference", None, c, True, name=f"reference_{on['route']}")
            if ref is None or ref.get("energy_kwh") is None:
                continue
            rows.append((n, c, _fmt(on["hover_time_s"], 1), _fmt(on["air_delay_s"], 1), _fmt(on["energy_kwh"], 1),
                         _fmt(on["energy_kwh"] - ref["energy_kwh"], 1)))  # fmt: skip
    out += _table(("row", "configuration", "hover (s)", "D_A (s)", "energy (kWh)", "more than the reference (kWh)"),
                  rows)  # fmt: skip
    return [*out, "", "(flights that land at V2 only: a diversion flies a different, shorter trip)", ""]


def _shapes(R: _Rows) -> list[str]:
    other = R.other_shape[0]["envelope"]
    out = [f"## Envelope shapes: {R.shape} (above) vs {other} in forward flight", ""]
    out += [f"The same flights with CAS, the forward-flight envelopes as {other} circles (each level the union of a "
            "circle on the ownship and one half a radius ahead; vertical flight keeps the circles).", ""]  # fmt: skip
    rows, worse, better = [], 0, 0
    for r in sorted(R.other_shape, key=lambda r: (r.get("spec_row") or 0, r["scenario"], r["configuration"])):
        if _kind(r) != "airborne":
            continue
        base = R.get("airborne", _row(r), r["configuration"], True)
        if base is None:
            continue
        d_cpa = (r["cpa_m"] or 0.0) - (base["cpa_m"] or 0.0)
        better += d_cpa > 1.0
        worse += d_cpa < -1.0
        rows.append((_row(r), r["configuration"], _fmt(base["cpa_m"]), _fmt(r["cpa_m"]), _fmt(base["air_delay_s"], 1),
                     _fmt(r["air_delay_s"], 1), "yes" if base["collision"] else "no", "yes" if r["collision"] else "no",
                     " > ".join(m for m in manoeuvre_sequence(r["events"]) if m != "DepartOnRoute")))  # fmt: skip
    out += _table(("row", "configuration", f"CPA {R.shape} (m)", f"CPA {other} (m)", f"D_A {R.shape} (s)",
                   f"D_A {other} (s)", f"collision {R.shape}", f"collision {other}", f"manoeuvres ({other})"),
                  rows)  # fmt: skip
    return [*out, "", f"CPA larger with {other} envelopes in {better} flights, smaller in {worse}.", ""]


def _sweep(R: _Rows) -> list[str]:
    out = ["## Hover time-out sweep (rows with a hover)", ""]
    rows = []
    for r in sorted(R.sweep, key=lambda r: (r["scenario"], r["configuration"], r["hover_timeout_s"])):
        base = R.get(_kind(r), _row(r), r["configuration"], True, name=r["scenario"])
        rows.append((r["scenario"], r["configuration"], _fmt(r["hover_timeout_s"]), _fmt(r["air_delay_s"], 1),
                     _fmt(base["air_delay_s"], 1) if base else "—", _fmt(r["hover_time_s"], 1),
                     _fmt(r["cpa_m"]), "yes" if r["collision"] else "no", r.get("destination") or "—",
                     _fmt(r.get("energy_kwh"), 1)))  # fmt: skip
    out += _table(("scenario", "configuration", "time-out (s)", "D_A (s)", "D_A without (s)", "hover (s)",
                   "CPA (m)", "collision", "landed", "energy (kWh)"), rows)  # fmt: skip
    return [*out, ""]
