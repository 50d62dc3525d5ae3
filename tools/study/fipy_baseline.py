#!/usr/bin/env python3
"""Finite-volume baselines of `otm_sim study`, solved with FiPy (pinned in
tools/study/requirements-study.txt, installed by the study command into target/pyenv-study).

Cases (kappa = 1, ball R = 1, density 1; all lengths in m, times in s):

  sphere1d N STEPS T1,T2..  the diffusing ball on FiPy's 1-D spherical grid r in [0, 7]
                            (the container radius; no-flux wall), N cells, implicit Euler with
                            STEPS equal steps to the last time. The cell holding r = R gets its
                            volume fraction of the ball (cell average of the indicator).
  sphere3d N STEPS T1,T2..  the same on a 3-D Cartesian grid [-4, 4]^3, N cells per axis
                            (no-flux box walls: at t = 0.2 the exact density at r = 3 is 1e-5
                            of the peak), initial indicator averaged on 4^3 sub-points per cell.
  ring N SCHEME             the hollow-cylinder pure advection in 2-D: a disc of radius 0.125
                            at radius 0.375 (ring 0.25-0.5) rotated by omega = 4 rad/s for one
                            revolution on a Cartesian grid [-0.5, 0.5]^2, N cells per axis,
                            SCHEME = upwind | vanleer, Courant number 0.5 on the ring's outer
                            radius (|u| = 2 m/s), implicit Euler; the ring's walls are imposed
                            through a stream function clamped to the ring (see ring()).
  peclet N SCHEME CFL KAPPA OMEGA T R L W PN
                            the high-Peclet study (src/study/peclet.rs): a disc of radius R
                            centred at (L, 0) rotating at OMEGA about the origin for a time T
                            while diffusing with KAPPA, on the grid [-W, W]^2 with N cells per
                            axis; SCHEME = upwind (implicit) | vanleer (FiPy's explicit TVD
                            term), implicit diffusion, dt = CFL h / (OMEGA W). The velocity
                            comes from the stream function -OMEGA r^2 / 2 clamped at r = W
                            (exactly divergence-free, no flux through the box).

Output: for the diffusion cases, one CSV on stdout with columns t,wall_s,x,y,z,rho,vol (x = r
for sphere1d; cell centres, densities and volumes) for the Rust side to score against its exact
solution; for `ring` one line `wall_s,peak,rms,mass_drift` (peak = max density / initial peak,
rms = mass-weighted RMS of |rho - rho_exact| over the peak, rho_exact = the initial cell-averaged
indicator, which one revolution maps onto itself); for `peclet` a first line
`wall_s,steps,mass_drift,cx,cy,peak` (cx, cy: centre of mass) and then the density bilinearly
interpolated from the cell centres at the PN^2 midpoints of [-W, W]^2 (x fastest), one a line.
Wall times cover term assembly and the solves, not interpreter start-up or mesh generation.
"""
import sys
import time

import numpy as np
import fipy as fp


def indicator_average(centers, h, radius, centre, sub=4):
    """Cell average of the indicator of |x - centre| < radius on cubic cells of side h."""
    dim = centers.shape[0]
    offs = (np.arange(sub) + 0.5) / sub - 0.5
    grids = np.meshgrid(*([offs] * dim), indexing="ij")
    frac = np.zeros(centers.shape[1])
    for k in range(sub**dim):
        d2 = np.zeros(centers.shape[1])
        for a in range(dim):
            d2 += (centers[a] + grids[a].flat[k] * h - centre[a]) ** 2
        frac += d2 < radius**2
    return frac / sub**dim


def sphere1d(n, steps, times):
    mesh = fp.SphericalGrid1D(nx=n, Lx=7.0)
    r = np.asarray(mesh.cellCenters[0])
    dr = 7.0 / n
    lo, hi = r - dr / 2, r + dr / 2
    # volume fraction of each shell inside r = 1
    frac = np.clip((np.minimum(hi, 1.0) ** 3 - lo**3) / (hi**3 - lo**3), 0.0, 1.0)
    phi = fp.CellVariable(mesh=mesh, value=frac)
    vol = np.asarray(mesh.cellVolumes)
    return run_diffusion(mesh, phi, steps, times, lambda: (r, 0 * r, 0 * r), vol)


def sphere3d(n, steps, times):
    L = 8.0
    h = L / n
    mesh = fp.Grid3D(nx=n, ny=n, nz=n, dx=h, dy=h, dz=h) + [[-L / 2], [-L / 2], [-L / 2]]
    c = np.asarray(mesh.cellCenters)
    phi = fp.CellVariable(mesh=mesh, value=indicator_average(c, h, 1.0, (0.0, 0.0, 0.0)))
    vol = np.asarray(mesh.cellVolumes)
    return run_diffusion(mesh, phi, steps, times, lambda: (c[0], c[1], c[2]), vol)


def run_diffusion(mesh, phi, steps, times, coords, vol):
    t_end = times[-1]
    dt = t_end / steps
    eq = fp.TransientTerm() == fp.DiffusionTerm(coeff=1.0)
    solver = fp.LinearPCGSolver(tolerance=1e-12, iterations=2000)
    x, y, z = coords()
    out = ["t,wall_s,x,y,z,rho,vol"]
    t = 0.0
    wall = 0.0
    k = 0
    for target in times:
        start = time.perf_counter()
        while t < target - 1e-12 * t_end:
            step = min(dt, target - t)
            eq.solve(var=phi, dt=step, solver=solver)
            t += step
            k += 1
        wall += time.perf_counter() - start
        rho = np.asarray(phi.value)
        keep = rho > 1e-12
        for i in np.nonzero(keep)[0]:
            out.append(f"{target},{wall:.6f},{x[i]:.17g},{y[i]:.17g},{z[i]:.17g},{rho[i]:.17g},{vol[i]:.17g}")
    print("\n".join(out))


def ring(n, scheme):
    L = 1.0
    h = L / n
    omega = 4.0
    mesh = fp.Grid2D(nx=n, ny=n, dx=h, dy=h) + [[-L / 2], [-L / 2]]
    c = np.asarray(mesh.cellCenters)
    rho0 = indicator_average(c, h, 0.125, (0.375, 0.0))
    phi = fp.CellVariable(mesh=mesh, value=rho0)
    # Face velocities from the stream function psi = -omega r^2 / 2 of the rotation, clamped to
    # the ring (r in [0.25, 0.5]): each face's flux is the difference of psi at its two ends,
    # so the discrete field is exactly divergence-free and no flux crosses the ring's walls
    # (a Cartesian grid does not fit the walls; this is the standard way to impose them).
    def psi(x, y):
        r = np.clip(np.hypot(x, y), 0.25, 0.5)
        return -omega * r**2 / 2

    xf = np.asarray(mesh.faceCenters)
    nrm = np.asarray(mesh.faceNormals)
    vertical = np.abs(nrm[0]) > 0.5
    ux = np.where(vertical, (psi(xf[0], xf[1] + h / 2) - psi(xf[0], xf[1] - h / 2)) / h, 0.0)
    uy = np.where(vertical, 0.0, -(psi(xf[0] + h / 2, xf[1]) - psi(xf[0] - h / 2, xf[1])) / h)
    u = fp.FaceVariable(mesh=mesh, rank=1, value=np.array([ux, uy]))
    term = {"upwind": fp.UpwindConvectionTerm, "vanleer": fp.VanLeerConvectionTerm}[scheme]
    eq = fp.TransientTerm() + term(coeff=u) == 0
    period = 2 * np.pi / omega
    # |u| = omega r <= 2 m/s in the ring
    steps = int(np.ceil(period / (0.5 * h / (omega * 0.5))))
    dt = period / steps
    vol = np.asarray(mesh.cellVolumes)
    m0 = float(np.sum(rho0 * vol))
    start = time.perf_counter()
    # A direct solve: FiPy's default iterative tolerance leaves residuals that show as overshoot.
    solver = fp.LinearLUSolver()
    for _ in range(steps):
        eq.solve(var=phi, dt=dt, solver=solver)
    wall = time.perf_counter() - start
    rho = np.asarray(phi.value)
    m = np.abs(rho) * vol
    rms = np.sqrt(np.sum(m * (rho - rho0) ** 2) / np.sum(m))
    print(f"{wall:.6f},{rho.max():.17g},{rms:.17g},{(np.sum(rho * vol) - m0) / m0:.17g}")


def peclet(n, scheme, cfl, kappa, omega, t_end, radius, arm, w, pn):
    h = 2 * w / n
    mesh = fp.Grid2D(nx=n, ny=n, dx=h, dy=h) + [[-w], [-w]]
    c = np.asarray(mesh.cellCenters)
    rho0 = indicator_average(c, h, radius, (arm, 0.0))
    phi = fp.CellVariable(mesh=mesh, value=rho0)

    def psi(x, y):
        r = np.minimum(np.hypot(x, y), w)
        return -omega * r**2 / 2

    xf = np.asarray(mesh.faceCenters)
    nrm = np.asarray(mesh.faceNormals)
    vertical = np.abs(nrm[0]) > 0.5
    ux = np.where(vertical, (psi(xf[0], xf[1] + h / 2) - psi(xf[0], xf[1] - h / 2)) / h, 0.0)
    uy = np.where(vertical, 0.0, -(psi(xf[0] + h / 2, xf[1]) - psi(xf[0] - h / 2, xf[1])) / h)
    u = fp.FaceVariable(mesh=mesh, rank=1, value=np.array([ux, uy]))
    term = {"upwind": fp.UpwindConvectionTerm, "vanleer": fp.VanLeerConvectionTerm}[scheme]
    eq = fp.TransientTerm() + term(coeff=u) == fp.DiffusionTerm(coeff=kappa)
    steps = int(np.ceil(t_end / (cfl * h / (omega * w))))
    dt = t_end / steps
    # Upwind makes the matrix non-symmetric (GMRES); explicit van Leer leaves the symmetric
    # transient + diffusion matrix (PCG).
    if scheme == "upwind":
        solver = fp.LinearGMRESSolver(tolerance=1e-10, iterations=1000)
    else:
        solver = fp.LinearPCGSolver(tolerance=1e-10, iterations=1000)
    vol = np.asarray(mesh.cellVolumes)
    m0 = float(np.sum(rho0 * vol))
    start = time.perf_counter()
    for _ in range(steps):
        eq.solve(var=phi, dt=dt, solver=solver)
    wall = time.perf_counter() - start
    rho = np.asarray(phi.value)
    m = float(np.sum(rho * vol))
    cx = float(np.sum(rho * vol * c[0]) / m)
    cy = float(np.sum(rho * vol * c[1]) / m)
    # Bilinear interpolation of the cell-centre values at the probes.
    d = 2 * w / pn
    p = -w + (np.arange(pn) + 0.5) * d
    f = (p + w) / h - 0.5
    i0 = np.clip(np.floor(f).astype(int), 0, n - 2)
    tx = np.clip(f - i0, 0.0, 1.0)
    g = rho.reshape(n, n)  # [j, i]: x fastest
    rows = (1 - tx)[:, None] * g[i0, :] + tx[:, None] * g[i0 + 1, :]  # [j_probe, i_cell]
    val = rows[:, i0] * (1 - tx)[None, :] + rows[:, i0 + 1] * tx[None, :]  # [j_probe, i_probe]
    out = [f"{wall:.6f},{steps},{(m - m0) / m0:.17g},{cx:.17g},{cy:.17g},{rho.max():.17g}"]
    out.extend(f"{v:.17g}" for v in val.ravel())
    print("\n".join(out))


def main(argv):
    case = argv[1]
    if case in ("sphere1d", "sphere3d"):
        n, steps = int(argv[2]), int(argv[3])
        times = [float(v) for v in argv[4].split(",")]
        (sphere1d if case == "sphere1d" else sphere3d)(n, steps, times)
    elif case == "peclet":
        n, scheme, cfl = int(argv[2]), argv[3], float(argv[4])
        kappa, omega, t_end, radius, arm, w = (float(v) for v in argv[5:11])
        peclet(n, scheme, cfl, kappa, omega, t_end, radius, arm, w, int(argv[11]))
    elif case == "ring":
        ring(int(argv[2]), argv[3])
    else:
        sys.exit(f"fipy_baseline.py: unknown case {case!r}")


if __name__ == "__main__":
    main(sys.argv)
