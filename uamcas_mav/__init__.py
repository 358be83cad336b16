"""uamcas-mav: UAM-CAS collision avoidance for eVTOL air taxis against non-cooperative traffic.

The decision core (``uamcas_mav.core``) is pure and deterministic; the MAVLink daemon, the
simulator and the batch tools are adapters around it.
"""

__version__ = "0.1.0"
