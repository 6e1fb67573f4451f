"""Mass, centre of mass and inertia tensor of the rigid body (an extruded planar outline)."""

import numpy as np

from memsgyro_sim.model.device import Body


def polygon_moments(vertices: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    """Area, centroid and second moments [Ixx=int y^2, Iyy=int x^2, Ixy=int xy] about the centroid.

    Green's theorem over the edges of a simple polygon (Steger 1996, "On the calculation of
    arbitrary moments of polygons"); orientation-independent.
    """
    x, y = vertices[:, 0], vertices[:, 1]
    xn, yn = np.roll(x, -1), np.roll(y, -1)
    cr = x * yn - xn * y
    a = 0.5 * cr.sum()
    cx = ((x + xn) * cr).sum() / (6 * a)
    cy = ((y + yn) * cr).sum() / (6 * a)
    sxx = ((y * y + y * yn + yn * yn) * cr).sum() / 12.0   # int y^2 dA about origin
    syy = ((x * x + x * xn + xn * xn) * cr).sum() / 12.0   # int x^2 dA
    sxy = ((x * yn + 2 * x * y + 2 * xn * yn + xn * y) * cr).sum() / 24.0
    s = np.sign(a)
    a, sxx, syy, sxy = abs(a), s * sxx, s * syy, s * sxy
    # Parallel-axis shift to the centroid.
    return a, np.array([cx, cy]), np.array([sxx - a * cy * cy, syy - a * cx * cx,
                                            sxy - a * cx * cy])


def body_mass_properties(body: Body) -> tuple[float, np.ndarray, np.ndarray]:
    """(mass [kg], CG [m], inertia about the CG in device axes [kg m^2]).

    Extruded outline of thickness t, density rho: I_zz = rho t (int x^2 + y^2 dA), and the
    out-of-plane terms add rho A t^3 / 12 (a prism's thickness moment).
    """
    if body.outline is None:
        return body.mass, np.asarray(body.cg, float), np.asarray(body.inertia, float)
    t, rho = body.thickness, body.density
    area, c, (jxx, jyy, jxy) = polygon_moments(body.outline.vertices())
    m = rho * t * area
    tz = area * t ** 2 / 12.0
    inertia = rho * t * np.array([[jxx + tz, -jxy, 0.0],
                                  [-jxy, jyy + tz, 0.0],
                                  [0.0, 0.0, jxx + jyy]])
    return m, np.array([c[0], c[1], body.z_bottom + 0.5 * t]), inertia
