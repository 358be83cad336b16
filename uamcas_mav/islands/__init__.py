"""The four islands of UAM-CAS as data: TOML files validated on load into frozen objects.

Island 1 geography (``geography.toml``), 2 ownship configurations (``configurations.toml``),
3 intruders (``intruders.toml``), 4 manoeuvres (``manoeuvres.toml``). The shipped files live in
``uamcas_mav/data``; a user points ``load_islands`` at a folder of their own to change the
geography, the aircraft or the envelopes without touching code.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from uamcas_mav.islands.configurations import Configurations, load_configurations
from uamcas_mav.islands.geography import Geography, load_geography
from uamcas_mav.islands.intruders import Intruders, load_intruders
from uamcas_mav.islands.manoeuvres import Manoeuvres, load_manoeuvres

DATA_DIR = Path(__file__).resolve().parent.parent / "data"


@dataclass(frozen=True)
class Islands:
    geography: Geography
    configurations: Configurations
    intruders: Intruders
    manoeuvres: Manoeuvres


def load_islands(data_dir: Path | None = None) -> Islands:
    folder = DATA_DIR if data_dir is None else Path(data_dir)
    return Islands(
        geography=load_geography(folder / "geography.toml"),
        configurations=load_configurations(folder / "configurations.toml"),
        intruders=load_intruders(folder / "intruders.toml"),
        manoeuvres=load_manoeuvres(folder / "manoeuvres.toml"),
    )
