"""The control side of aero-twin: the paper's simple learning controller, PID and LQR.

Nothing here imports MuJoCo, pymavlink or ``twin.plants.mujoco_plant``: a controller sees measurements and
references and returns voltages, so the same object drives the twin, the analytic model, a remote
vehicle or the real stand.
"""
