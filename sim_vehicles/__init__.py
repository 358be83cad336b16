"""The built-in software-in-the-loop simulator: ownship dynamics, intruders and the sensor."""
