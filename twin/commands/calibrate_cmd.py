"""``aero-twin calibrate``: placeholder until the fit lands (replaced below)."""


def register(sub) -> None:
    pass
