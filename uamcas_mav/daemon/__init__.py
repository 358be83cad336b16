"""The CAS companion daemon: MAVLink in, the decision core, guided-mode commands out."""
