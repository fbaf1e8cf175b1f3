"""A quarter car for the tests: a vehicle FMU that is not ours (other names, other model).

Classic RK4 with fixed sub-steps; the road height input is held over each step.
"""

PARAMETERS = {  # name -> (start, unit, min, max, description)
    "sprung_mass": (300.0, "kg", 1.0, None, "quarter of the body mass"),
    "unsprung_mass": (40.0, "kg", 1.0, None, "wheel mass"),
    "spring_rate": (20000.0, "N/m", 1000.0, 100000.0, "suspension spring rate"),
    "damper_rate": (1500.0, "N.s/m", 0.0, None, "suspension damping"),
    "tyre_rate": (180000.0, "N/m", 1.0, None, "tyre vertical stiffness"),
}
SUBSTEPS = 20


def derivatives(x, road, p):
    zs, zu, vs, vu = x
    force = p["spring_rate"] * (zs - zu) + p["damper_rate"] * (vs - vu)
    return (vs, vu, -force / p["sprung_mass"],
            (force - p["tyre_rate"] * (zu - road)) / p["unsprung_mass"])


def rk4(x, road, p, h):
    for _ in range(SUBSTEPS):
        dt = h / SUBSTEPS
        k1 = derivatives(x, road, p)
        k2 = derivatives([a + 0.5 * dt * b for a, b in zip(x, k1)], road, p)
        k3 = derivatives([a + 0.5 * dt * b for a, b in zip(x, k2)], road, p)
        k4 = derivatives([a + dt * b for a, b in zip(x, k3)], road, p)
        x = [a + dt / 6 * (b1 + 2 * b2 + 2 * b3 + b4) for a, b1, b2, b3, b4 in zip(x, k1, k2, k3, k4)]
    return x


def outputs(x, road, p):
    """body_acc, susp_travel"""
    return derivatives(x, road, p)[2], x[0] - x[1]
