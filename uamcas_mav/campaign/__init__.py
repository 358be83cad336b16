"""The validation campaign (SPEC section 4): every scenario x configuration x CAS on/off, flown in
parallel processes, written as results.csv / results.json, a report and figures.

Rooms: ``plan`` (which flights), ``runner`` (flying them, in process or over MAVLink), ``results``
(the files), ``paper`` (the seed paper's published figures, to compare with), ``report`` (report.md)
and ``figures`` (the PNGs). The CLI is ``uamcas_mav.campaign.cli``.
"""
