"""Real hardware behind the Plant interface.

:mod:`twin.plants.hardware.quanser` drives a Quanser AERO through Quanser's HIL Python API, imported only
when that backend is chosen; :mod:`twin.plants.hardware.fake_hil` is a stand-in card with the same methods,
for tests and for trying the vehicle's hardware path without a stand.
"""
