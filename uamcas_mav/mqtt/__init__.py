"""Events for operations centres, dashboards and logging, over MQTT (SPEC section 6)."""
