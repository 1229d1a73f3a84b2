"""The patent's PID (Eq. 23) as a recurrence, with saturation and anti-windup.

Run: .venv/bin/python examples/regulator_pid.py
"""

from kneectl.regulation.pid import PIDGains, PIDRegulator, pid_coefficients

gains = PIDGains(kp_nm_per_rad=1500.0, ki_nm_per_rad_s=500.0, kd_nms_per_rad=30.0)
coefficients = pid_coefficients(gains, period_s=0.001)    # b0, b1, b2 of Eq. 22
print("Eq. 22 coefficients:", coefficients)
pid = PIDRegulator(coefficients, output_min_nm=-80.0, output_max_nm=80.0)
for k in range(5):
    print(f"step {k}: torque {pid.step(setpoint=0.2, measured=0.0):+.1f} N·m")
