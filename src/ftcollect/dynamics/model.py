"""The arm's rigid-body dynamics, linear in its inertial parameters.

    M(q) q̈ + C(q, q̇) q̇ + g(q) = Y(q, q̇, q̈) θ

θ holds, per joint of the Pinocchio model of the scene (RobotModel.pin: the MJCF's bodies,
those welded to a link merged into it, the F/T sensor and the tool into link 6), the ten
dynamic parameters in Pinocchio's order — mass m, first moments m c_x, m c_y, m c_z, and the
inertia about the joint frame's origin Ixx, Ixy, Iyy, Ixz, Iyz, Izz — and then each joint's
armature (the rotor inertia reflected through the gear: a column q̈_j in row j). Y is
Pinocchio's `computeJointTorqueRegressor` with the armature columns added; with the MJCF's
CAD values it reproduces MuJoCo's inverse dynamics (tests/test_dynamics.py holds the two equal).

Not every parameter shows in the torques: link 1 turns about a vertical axis, masses of
outer links enter only in combinations, and so on. `BaseParameters` finds the combinations
that do (the base parameters, Gautier's numerical method: QR with column pivoting of the
regressor at random states) and maps θ to them and back. `ArmDynamics.with_parameters`
gives the dynamics of another θ (an identified one): the mass matrix, Cᵀq̇ − g and the F/T
frame's Jacobian the momentum observer needs each period.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin
import scipy.linalg

from ftcollect.errors import DynamicsError
from ftcollect.robots.model import RobotModel

DYNAMIC = ("m", "mx", "my", "mz", "Ixx", "Ixy", "Iyy", "Ixz", "Iyz", "Izz")   # Pinocchio's order
PER_JOINT = len(DYNAMIC)


def parameter_names(joints: int) -> tuple[str, ...]:
    """'m1', 'mx1', ... 'Izz6', then the armatures 'Ia1'..'Ia6'."""
    return tuple(f"{p}{j}" for j in range(1, joints + 1) for p in DYNAMIC) + \
        tuple(f"Ia{j}" for j in range(1, joints + 1))


@dataclass(frozen=True)
class BaseParameters:
    """The identifiable combinations of θ: β = θ[independent] + K θ[dependent], and
    Y θ = Y[:, independent] β for every state."""

    independent: np.ndarray          # column indices of θ kept
    dependent: np.ndarray            # the others, each a combination of the kept ones
    K: np.ndarray                    # (len(independent), len(dependent))
    names: tuple[str, ...]           # of θ

    @property
    def count(self) -> int:
        return len(self.independent)

    def of(self, theta: np.ndarray) -> np.ndarray:
        return theta[self.independent] + self.K @ theta[self.dependent]

    def lift(self, beta: np.ndarray, reference: np.ndarray) -> np.ndarray:
        """A full θ with these base parameters: the dependent ones as in `reference` (the CAD
        values), the kept ones adjusted so that of(θ) == beta."""
        theta = np.array(reference, dtype=float)
        theta[self.independent] = beta - self.K @ reference[self.dependent]
        return theta

    def sign_bounded(self) -> np.ndarray:
        """Indices of the base parameters that are one physical parameter alone (nothing
        absorbed) and must be >= 0: a mass, a principal moment of inertia, an armature. The
        identification holds these at >= 0: physical consistency where the base parameters
        let it be enforced (a combination's sign says nothing)."""
        out = []
        for row, col in enumerate(self.independent):
            alone = not np.any(np.abs(self.K[row]) > 1e-9)
            name = self.names[col].rstrip("0123456789")
            if alone and name in ("m", "Ixx", "Iyy", "Izz", "Ia"):
                out.append(row)
        return np.asarray(out, dtype=int)

    def labels(self, limit: int = 4) -> tuple[str, ...]:
        """Each base parameter in words: its kept parameter and what it absorbs, e.g.
        'Izz2 + Iyy3 + 0.16 m3 + …'."""
        out = []
        for row, col in enumerate(self.independent):
            terms = [(abs(k), k, self.names[d]) for k, d in zip(self.K[row], self.dependent) if abs(k) > 1e-9]
            terms.sort(key=lambda t: -t[0])
            text = self.names[col]
            for _, k, name in terms[:limit]:
                sign = "+" if k > 0 else "-"
                text += f" {sign} {name}" if abs(abs(k) - 1) < 1e-9 else f" {sign} {abs(k):.3g} {name}"
            if len(terms) > limit:
                text += " + …"
            out.append(text)
        return tuple(out)


class ArmDynamics:
    """The rigid-body dynamics of a RobotModel's arm for one parameter vector θ (the CAD
    values unless `with_parameters` gave others)."""

    def __init__(self, model: RobotModel, theta: np.ndarray | None = None) -> None:
        self.robot = model
        self.model = pin.Model(model.pin)                   # a copy: its inertias get replaced
        self.joints = self.model.nv
        if not model.pin.existFrame("ft_frame"):
            raise DynamicsError(f"the scene of {model.scene.robot} has no F/T sensor frame (ft_frame): the model-based "
                                "estimator gives the wrench at the sensor, so the scene needs its sensor")
        self.ft_frame = self.model.getFrameId("ft_frame")
        self.names = parameter_names(self.joints)
        cad = np.concatenate([model.pin.inertias[j].toDynamicParameters() for j in range(1, self.joints + 1)]
                             + [np.asarray(model.pin.armature, dtype=float)])
        self.cad = cad
        self.theta = cad.copy() if theta is None else np.asarray(theta, dtype=float)
        if self.theta.shape != cad.shape:
            raise DynamicsError(f"{len(self.theta)} dynamic parameters for {len(cad)} ({self.joints} joints x "
                                f"{PER_JOINT} + armatures)")
        if theta is not None:
            self._set(self.theta)
        self.data = self.model.createData()
        # M(q) q̇ as the inverse dynamics of (q, 0, q̇) without gravity: cheaper than the
        # matrix (Pinocchio's crba fills one triangle; completing it costs more than this)
        self._no_gravity = pin.Model(self.model)
        self._no_gravity.gravity.linear[:] = 0.0
        self._no_gravity_data = self._no_gravity.createData()
        self._zero = np.zeros(self.joints)

    def _set(self, theta: np.ndarray) -> None:
        n = self.joints
        for j in range(n):
            pi = theta[PER_JOINT * j:PER_JOINT * (j + 1)]
            if abs(pi[0]) < 1e-9:
                raise DynamicsError(f"the parameters give link {j + 1} no mass ({pi[0]:.3g} kg): Pinocchio cannot "
                                    "hold it; identify with a stronger CAD prior")
            self.model.inertias[j + 1] = pin.Inertia.FromDynamicParameters(pi)
        self.model.armature = np.asarray(theta[PER_JOINT * n:], dtype=float)

    def with_parameters(self, theta: np.ndarray) -> ArmDynamics:
        """The same arm with the dynamic parameters θ (a vector of parameter_names' length)."""
        return ArmDynamics(self.robot, theta)

    # -- batch: one row per frame --------------------------------------------------------
    def regressor(self, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray, columns: np.ndarray | None = None
                  ) -> np.ndarray:
        """Y (n, joints, parameters) with Y[k] θ the joint torques (Nm) of frame k; only the
        given columns of θ when `columns` is set (the base parameters' independent ones)."""
        n, dof = len(q), self.joints
        m, d = self.robot.pin, self.robot.pin.createData()
        width = PER_JOINT * dof
        rows = np.arange(dof)
        compute = pin.computeJointTorqueRegressor
        chunk = 4096                           # whole rows per frame, the columns picked per chunk
        buf = np.zeros((min(n, chunk), dof, width + dof))
        out = buf if columns is None and n <= chunk else \
            np.empty((n, dof, width + dof if columns is None else len(columns)))
        for a in range(0, n, chunk):
            b = min(n, a + chunk)
            part = buf[:b - a]
            for k in range(a, b):
                part[k - a, :, :width] = compute(m, d, q[k], qd[k], qdd[k])
            part[:, rows, width + rows] = qdd[a:b]
            if out is not buf:
                out[a:b] = part if columns is None else part[:, :, columns]
        return out

    def mass_matrices(self, q: np.ndarray) -> np.ndarray:
        """M(q) (n, joints, joints) with this θ (armature included)."""
        m, d = self.model, self.data
        out = np.empty((len(q), self.joints, self.joints))
        for k in range(len(q)):
            out[k] = pin.crba(m, d, q[k])
        upper = np.triu(out)                      # crba fills the upper triangle
        return upper + np.triu(upper, 1).transpose(0, 2, 1)

    def sensor_jacobians(self, q: np.ndarray) -> np.ndarray:
        """J (n, 6, joints): the F/T frame's twist [v; ω] in its own axes per joint velocity,
        so that τ = Jᵀ w for a wrench w = [f; t] at the sensor in the sensor frame."""
        m, d = self.model, self.data
        out = np.empty((len(q), 6, self.joints))
        for k in range(len(q)):
            out[k] = pin.computeFrameJacobian(m, d, q[k], self.ft_frame, pin.LOCAL)
        return out

    def inverse_dynamics(self, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray) -> np.ndarray:
        """M q̈ + C q̇ + g (n, joints) with this θ (armature included)."""
        m, d = self.model, self.data
        return np.array([pin.rnea(m, d, q[k], qd[k], qdd[k]) for k in range(len(q))])

    # -- online: one frame ---------------------------------------------------------------
    def observer_terms(self, q: np.ndarray, qd: np.ndarray, q_prev: np.ndarray | None, period: float
                       ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(p = M(q) q̇, Cᵀ(q, q̇) q̇ − g(q), J of the F/T frame) for one frame: what the
        momentum observer needs, without q̈. Cᵀq̇ − g = Ṁq̇ − (C q̇ + g), with Ṁq̇ taken over
        the frame, (M(q) − M(q_prev)) q̇ / Δt (q_prev: the previous frame's q; None at the
        first frame, where q̇ is 0): four of Pinocchio's recursions (M q̇ is the inverse
        dynamics of (q, 0, q̇) without gravity) instead of the Coriolis matrix and its
        product, the observer's largest cost."""
        p, before, nle, J = self.observer_parts(q, qd, q_prev)
        if before is None:
            return p, -nle, J
        return p, (p - before) / period - nle, J

    def observer_parts(self, q: np.ndarray, qd: np.ndarray, q_prev: np.ndarray | None
                       ) -> tuple[np.ndarray, np.ndarray | None, np.ndarray, np.ndarray]:
        """(M(q) q̇, M(q_prev) q̇ or None, C q̇ + g, J): observer_terms before its arithmetic,
        which the observer's per-period step does in floats."""
        m, d = self.model, self.data
        p = pin.rnea(self._no_gravity, self._no_gravity_data, q, self._zero, qd)
        nle = pin.nonLinearEffects(m, d, q, qd)
        J = pin.computeFrameJacobian(m, d, q, self.ft_frame, pin.LOCAL)
        before = None if q_prev is None else pin.rnea(self._no_gravity, self._no_gravity_data, q_prev, self._zero, qd)
        return p, before, nle, J

    def coriolis_transpose_minus_gravity(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """Cᵀ(q, q̇) q̇ − g(q) from Pinocchio's Coriolis matrix: the continuous-time term that
        observer_terms approximates over a frame (tests hold them close)."""
        C = pin.computeCoriolisMatrix(self.model, self.data, q, qd)
        return qd @ C - pin.computeGeneralizedGravity(self.model, self.data, q)

    def check(self, samples: int = 20, seed: int = 0) -> float:
        """The largest relative difference between Pinocchio's inverse dynamics with this θ
        and Y θ at random states; DynamicsError when above 1e-6 (parameters Pinocchio cannot
        hold accurately)."""
        rng = np.random.default_rng(seed)
        lim = self.robot.position_limits
        q = rng.uniform(lim[:, 0], lim[:, 1], (samples, self.joints))
        qd, qdd = rng.normal(size=(2, samples, self.joints))
        a = self.inverse_dynamics(q, qd, qdd)
        b = self.regressor(q, qd, qdd) @ self.theta
        err = float(np.abs(a - b).max() / max(1.0, float(np.abs(b).max())))
        if err > 1e-6:
            raise DynamicsError(f"the dynamic parameters do not survive Pinocchio's conversion (relative error "
                                f"{err:.2g}); identify with a stronger CAD prior")
        return err

    def base_parameters(self, samples: int = 300, seed: int = 0, tolerance: float = 1e-8) -> BaseParameters:
        """The base parameters from the regressor at random states (positions within the
        joint limits, velocities and accelerations standard normal): QR with column pivoting,
        rank where |R_ii| falls below `tolerance` times the largest."""
        rng = np.random.default_rng(seed)
        lim = self.robot.position_limits
        q = rng.uniform(lim[:, 0], lim[:, 1], (samples, self.joints))
        qd, qdd = rng.normal(size=(2, samples, self.joints))
        Y = self.regressor(q, qd, qdd).reshape(-1, len(self.cad))
        _, R, piv = scipy.linalg.qr(Y, mode="economic", pivoting=True)
        diag = np.abs(np.diag(R))
        rank = int(np.sum(diag > tolerance * diag[0]))
        independent, dependent = piv[:rank], piv[rank:]
        K = scipy.linalg.solve_triangular(R[:rank, :rank], R[:rank, rank:])
        order = np.argsort(independent)                      # kept columns in θ's order
        return BaseParameters(independent[order], dependent, K[order], self.names)


def physically_consistent(theta: np.ndarray, joints: int) -> list[str]:
    """What keeps θ from describing real bodies, per link: a mass or armature that is not
    positive, or a pseudo-inertia [[tr(I)/2 1 − I, h], [hᵀ, m]] that is not positive
    definite (Wensing et al. 2017: the condition for a density to exist). Empty when every
    link passes."""
    out = []
    for j in range(joints):
        m, hx, hy, hz, ixx, ixy, iyy, ixz, iyz, izz = theta[PER_JOINT * j:PER_JOINT * (j + 1)]
        inertia = np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])
        h = np.array([hx, hy, hz])
        pseudo = np.zeros((4, 4))
        pseudo[:3, :3] = 0.5 * np.trace(inertia) * np.eye(3) - inertia
        pseudo[:3, 3] = pseudo[3, :3] = h
        pseudo[3, 3] = m
        if m <= 0:
            out.append(f"link {j + 1}: mass {m:.3g} kg")
        elif np.linalg.eigvalsh(pseudo).min() <= 0:
            out.append(f"link {j + 1}: inertia not that of a body (pseudo-inertia not positive definite)")
    armature = theta[PER_JOINT * joints:]
    for k in np.flatnonzero(armature < 0):
        out.append(f"joint {int(k) + 1}: armature {armature[k]:.3g} kg m²")
    return out
