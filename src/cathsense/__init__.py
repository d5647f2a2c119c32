"""cathsense: sensorless contact sensing for multi-segment tendon-driven catheter robots."""

__version__ = "0.1.0"
