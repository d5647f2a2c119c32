"""Tests of the vibrotactile renderer, glove devices, protocol and firmware codec."""
