"""The devices a controller runs on, behind one :class:`~kneectl.devices.device.Device`
protocol (:mod:`kneectl.devices.device`: the sensor frame, the command, the insole source):
the simulated leg and replay (:mod:`~kneectl.devices.sim`), the Open-Source Leg on hardware or
offline (:mod:`~kneectl.devices.osl`, :mod:`~kneectl.devices.osl_offline`), an LSL stream
(:mod:`~kneectl.devices.lsl`) and the Open-Source Leg in MuJoCo
(:mod:`~kneectl.devices.osl_mujoco`). Beside the plant models (:mod:`kneectl.plant`), which
they use; hardware, streaming and physics packages are imported lazily (extras).
"""
