"""Cylinder kinematics: lengths and moment arms of the lift, tilt (Z-bar) and steering cylinders.

The cylinders are not separate PyBullet bodies (see docs/vehicle.md, "Shortcuts"): the boom,
bucket and waist are revolute joints, and each cylinder group acts on its joint through the
exact kinematics of its pins. For a joint angle q and cylinder length L(q) the virtual-work
identity F * dL = tau * dq gives the joint torque tau = F * dL/dq and the joint rate
dq/dt = v / (dL/dq). All maths is plain-float 2-D (x, z) in the front frame, origin at the
boom pivot, positive angles counter-clockwise seen from the vehicle's right side (boom up,
bucket curl = lip up).
"""
from __future__ import annotations

import math


def _rot(a, p):
    c, s = math.cos(a), math.sin(a)
    return (c * p[0] - s * p[1], s * p[0] + c * p[1])


class LiftKinematics:
    """Boom angle q (0 = lowest) -> lift cylinder length; frame pin A, boom pin B (at q = 0)."""

    def __init__(self, frame_pin, boom_pin):
        self.A = tuple(frame_pin)
        self.B = tuple(boom_pin)

    def length(self, q):
        bx, bz = _rot(q, self.B)
        return math.hypot(bx - self.A[0], bz - self.A[1])

    def length_and_arm(self, q):
        """(L, dL/dq): the arm is the moment arm of the cylinder force about the boom pivot."""
        bx, bz = _rot(q, self.B)
        dx, dz = bx - self.A[0], bz - self.A[1]
        L = math.hypot(dx, dz)
        # dB/dq = (-bz, bx); dL/dq = (d . dB/dq) / L
        return L, (-bz * dx + bx * dz) / L


class ZBarKinematics:
    """Tilt cylinder through a Z-bar: front-frame pin A -> crank upper pin F; crank pivot C on the
    boom; crank lower pin D -> link -> bucket pin G; bucket pivot E on the boom.

    Bucket angle th (relative to the boom, + = curl) fixes D (four-bar closure) and so F; the
    boom angle q rotates C, E, F about the boom pivot. Cylinder length L(q, th) = |R(q) F(th) - A|.
    Extending the cylinder curls the bucket back."""

    def __init__(self, frame_pin, crank_pivot, r_lower, r_upper, lower_dir, bucket_pivot, bucket_pin):
        self.A = tuple(frame_pin)
        self.C = tuple(crank_pivot)
        self.E = tuple(bucket_pivot)
        self.G0 = tuple(bucket_pin)  # in bucket frame (relative to E) at th = 0
        self.rd, self.rf = float(r_lower), float(r_upper)
        n = math.hypot(*lower_dir)
        d0 = (self.C[0] + self.rd * lower_dir[0] / n, self.C[1] + self.rd * lower_dir[1] / n)
        g = self._G(0.0)
        self.link = math.hypot(d0[0] - g[0], d0[1] - g[1])

    def _G(self, th):
        gx, gz = _rot(th, self.G0)
        return (self.E[0] + gx, self.E[1] + gz)

    def crank_F(self, th):
        """Upper crank pin F in the boom frame, or None where the linkage cannot close."""
        G = self._G(th)
        C = self.C
        dx, dz = G[0] - C[0], G[1] - C[1]
        d = math.hypot(dx, dz)
        a = (self.rd ** 2 - self.link ** 2 + d * d) / (2 * d)
        h2 = self.rd ** 2 - a * a
        if h2 < 0:
            return None
        h = math.sqrt(h2)
        ux, uz = dx / d, dz / d
        # two circle intersections; the Z-bar's lower pin is the one below the crank pivot
        p1 = (C[0] + a * ux - h * uz, C[1] + a * uz + h * ux)
        p2 = (C[0] + a * ux + h * uz, C[1] + a * uz - h * ux)
        D = p1 if p1[1] < p2[1] else p2
        k = self.rf / self.rd
        return (C[0] - (D[0] - C[0]) * k, C[1] - (D[1] - C[1]) * k)

    def _crank(self, th):
        F = self.crank_F(th)
        if F is None:
            raise ValueError(f"Z-bar cannot close at bucket angle {math.degrees(th):.1f} deg")
        return F

    def _length_at(self, q, F):
        fx, fz = _rot(q, F)
        return math.hypot(fx - self.A[0], fz - self.A[1])

    def length(self, q, th):
        return self._length_at(q, self._crank(th))

    def partials(self, q, th, h=1e-5):
        """(L, dL/dq, dL/dth) by central differences (the closed-form Jacobian of the four-bar
        is longer than it is worth); the crank pin at th serves the three lengths at th (the same
        values as five separate `length` calls: this runs every physics step)."""
        F = self._crank(th)
        L = self._length_at(q, F)
        dq = (self._length_at(q + h, F) - self._length_at(q - h, F)) / (2 * h)
        dth = (self._length_at(q, self._crank(th + h)) - self._length_at(q, self._crank(th - h))) / (2 * h)
        return L, dq, dth


class SteerKinematics:
    """Waist angle phi (+ = front frame turned left) -> left and right steering cylinder lengths.

    Rear pin (x, y) on the rear frame, front pin on the front frame (both relative to the waist
    axis), the right cylinder mirrored in y. The steering command is the velocity of the
    'equivalent' cylinder L_eq = (L_right - L_left) / 2, which extends when turning left."""

    def __init__(self, rear_pin, front_pin):
        self.R = tuple(rear_pin)
        self.F = tuple(front_pin)

    def lengths(self, phi):
        out = []
        for s in (1.0, -1.0):  # left, right
            fx, fy = _rot(phi, (self.F[0], s * self.F[1]))
            out.append(math.hypot(fx - self.R[0], fy - s * self.R[1]))
        return out[0], out[1]

    def length_and_arm(self, phi, h=1e-5):
        """(L_eq, dL_eq/dphi) for the equivalent cylinder."""
        def eq(a):
            l, r = self.lengths(a)
            return 0.5 * (r - l)
        return eq(phi), (eq(phi + h) - eq(phi - h)) / (2 * h)
