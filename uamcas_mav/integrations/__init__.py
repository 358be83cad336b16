"""Plug-ins for other people's programs (ground stations), loaded by them, not by uamcas."""
