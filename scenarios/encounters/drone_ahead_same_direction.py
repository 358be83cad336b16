"""Encounter: a slower drone ahead on route1, flying the same way (scenario 7). Pass: UAM-CAS flies a
parallel offset to the right past it (the drone ahead has right of way) and resumes, the closest
approach stays outside the warning envelope, the mission completes and the vehicle lands at V2.

Run with the daemon beside any vehicle, the intruder fed to it (the built-in SITL's scenario, or
`uamcas emit` for ArduPilot / PX4):  python scenarios/encounters/drone_ahead_same_direction.py --connect udpin://0.0.0.0:14540
"""

import asyncio

from uamcas_mav.encounters import Encounter, parser, verdict

SCENARIO = "scenarios/airborne/07_drone_same_direction_predictable.toml"  # feeds the intruder in CI


async def main() -> int:
    args = parser(__doc__).parse_args()
    async with Encounter(args) as enc:
        await enc.start_route("route1")
        await enc.until_landed(timeout_s=args.timeout)
        return verdict("drone ahead, same direction", [
            enc.manoeuvre("ParallelOffset"),
            enc.outside("warning"),
            enc.mission_completed(),
            enc.landed_at("V2", within_m=60.0),
        ])  # fmt: skip


if __name__ == "__main__":
    raise SystemExit(asyncio.run(main()))
