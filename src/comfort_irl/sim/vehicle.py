"""Vehicle parameters: TORCS 1.3.7's car1-trb1 (the SCR championship car) in a frozen dataclass.

Sources: ``data/cars/models/car1-trb1/car1-trb1.xml`` of TORCS 1.3.7 (mass, CG height, weight
split, axle and wheel positions, tyres, engine curve, gears, final drive, brakes, steer lock,
suspension) and TORCS simuv2 (``wheel.cpp``: magic-formula constants C = 2 - 2 asin(RFactor)/pi,
B = stiffness / C, E = 0.7; ``steer.cpp``: steer lock and max steer speed). Where TORCS derives a
value (yaw inertia, wheel rates) or the car file is silent (engine inertia), the field's comment
says how the number was reached. ``kernel_array()`` packs the values the Numba kernel reads.

What the model leaves out on purpose (single-track model on a flat road): roll and pitch
(longitudinal load transfer is kept), wings, turbo, fuel mass, tyre temperature and wear, the
load sensitivity of mu as a function of the instantaneous load (it is applied at the static load
of each axle), TORCS's force relaxation filters, and the limited-slip differential (torque is
split equally between the rear wheels).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

__all__ = ["VehicleParams", "GRAVITY", "AIR_DENSITY", "LBS_PER_IN", "P"]

GRAVITY = 9.80665  # m/s^2; lateral accelerations are reported in units of this g
AIR_DENSITY = 1.1948  # kg/m^3, TORCS simuv2 (AIR_DENSITY)
LBS_PER_IN = 175.126835  # N/m per lbs/in (TORCS car files give springs in lbs/in)


@dataclasses.dataclass(frozen=True)
class VehicleParams:
    """car1-trb1 defaults; lengths in m, masses in kg, angles in degrees unless named _rad."""

    # --- body (car1-trb1.xml, section Car)
    mass_kg: float = 1150.0
    cg_height_m: float = 0.25  # "GC height": also the rest value of the heave state
    z_sensor_offset_m: float = 0.0  # added to the z sensor: TORCS reports the CG above the road (sim/torcs_fit.toml)
    front_weight_fraction: float = 0.52  # "front-rear weight repartition"
    body_length_m: float = 4.52
    body_width_m: float = 1.94
    mass_repartition_coef: float = 0.62  # TORCS "mass repartition coefficient", scales the inertia
    # --- axles and wheels in the car's frame (x forward, y left), car1-trb1.xml
    front_axle_x_m: float = 1.22
    rear_axle_x_m: float = -1.42
    front_wheel_y_m: float = 0.84  # |ypos| of the front wheels
    rear_wheel_y_m: float = 0.80
    # 18 in rims: 0.2286 m + 255 mm * 0.40 front, + 330 mm * 0.30 rear
    front_tyre_radius_m: float = 0.3306
    rear_tyre_radius_m: float = 0.3276
    wheel_inertia_kgm2: float = 1.22
    front_brake_inertia_kgm2: float = 0.1241
    rear_brake_inertia_kgm2: float = 0.0714
    # --- tyres (magic formula of TORCS simuv2 wheel.cpp, car1-trb1 values)
    tyre_stiffness: float = 20.0  # Ca
    tyre_dynamic_friction: float = 0.80  # RFactor ("dynamic friction" 80 %)
    tyre_e_factor: float = 0.7  # EFactor, TORCS default (not set in the car file)
    tyre_mu: float = 1.6
    # grip of each axle relative to car1-trb1's: 1 from the car file; fitted to TORCS traces for
    # dynamics "torcs" (sim/torcs_fit.toml), standing for what the model leaves out of the tyres
    front_grip_factor: float = 1.0
    rear_grip_factor: float = 1.0
    load_factor_min: float = 0.8  # TORCS lfMin / lfMax defaults; opLoad = 1.2 x static load
    load_factor_max: float = 1.6
    rolling_resistance: float = 0.02
    # --- aerodynamics (car1-trb1.xml, section Aerodynamics; wings left out)
    drag_cx: float = 0.35
    front_area_m2: float = 1.92
    front_clift: float = 0.69
    rear_clift: float = 0.70
    # --- engine (car1-trb1.xml, section Engine)
    idle_rpm: float = 900.0
    limiter_rpm: float = 9152.0
    max_rpm: float = 10000.0
    torque_curve_rpm: tuple[float, ...] = (0, 1000, 2000, 3000, 4000, 5000, 6000, 7000, 8000, 9000, 10000)
    torque_curve_nm: tuple[float, ...] = (100, 160, 190, 280, 350, 405, 443, 465, 483, 415, 360)
    # TORCS default engine inertia (car file silent) + clutch pressure plate 0.115
    engine_inertia_kgm2: float = 0.2423 + 0.115
    # engine braking with the throttle closed, as a fraction of the full-load torque at that rpm
    # (an assumption of this model: about 0.1 g of deceleration at 80 km/h in 2nd gear)
    engine_brake_fraction: float = 0.1
    # --- gearbox and drivetrain (car1-trb1.xml, sections Gearbox, Rear Differential)
    gear_ratios: tuple[float, ...] = (3.0, 1.9, 1.4, 1.1, 0.9, 0.77)
    gear_efficiency: tuple[float, ...] = (0.955, 0.957, 0.950, 0.983, 0.948, 0.940)
    reverse_ratio: float = -4.0
    reverse_efficiency: float = 0.957
    final_drive: float = 4.5
    differential_efficiency: float = 0.9625
    shift_time_s: float = 0.15  # no drive torque for this long after a gear change
    drive: str = "RWD"
    # --- steering (car1-trb1.xml, section Steer; rate limit as TORCS simuv2 steer.cpp)
    steer_lock_deg: float = 21.0
    max_steer_speed_deg_s: float = 360.0
    # --- brakes (car1-trb1.xml, section Brake System and per-wheel brakes)
    brake_max_pressure_pa: float = 29000e3
    brake_front_fraction: float = 0.54
    front_brake_disk_diameter_m: float = 0.380
    rear_brake_disk_diameter_m: float = 0.330
    front_brake_piston_area_m2: float = 50e-4
    rear_brake_piston_area_m2: float = 25e-4
    brake_mu: float = 0.4
    # --- heave (car1-trb1.xml suspensions: spring 5500 lbs/in, bellcrank 1.1, slow bump/rebound
    # 400/300 front and 300/400 rear lbs/in/s). Wheel rate = spring * bellcrank^2 (TORCS scales
    # the travel by the bellcrank in susp.cpp); four wheels in parallel, the whole mass on them.
    suspension_spring_lbs_in: float = 5500.0
    suspension_bellcrank: float = 1.1
    suspension_damping_lbs_in_s: float = 350.0  # mean of slow bump and slow rebound

    def __post_init__(self) -> None:
        if len(self.torque_curve_rpm) != len(self.torque_curve_nm) or len(self.torque_curve_rpm) < 2:
            raise ValueError("torque_curve_rpm and torque_curve_nm need the same length (>= 2)")
        if len(self.gear_ratios) != 6 or len(self.gear_efficiency) != 6:
            raise ValueError("gear_ratios and gear_efficiency need 6 entries (gears 1..6)")
        if self.drive != "RWD":
            raise ValueError("only rear-wheel drive (RWD, as car1-trb1) is modelled")
        for name in ("mass_kg", "cg_height_m", "front_tyre_radius_m", "rear_tyre_radius_m", "tyre_mu",
                     "steer_lock_deg", "final_drive", "front_grip_factor", "rear_grip_factor"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0")
        if not 0.0 < self.front_weight_fraction < 1.0:
            raise ValueError("front_weight_fraction must lie in (0, 1)")

    # --- derived quantities -------------------------------------------------------------------
    @property
    def wheelbase_m(self) -> float:
        return self.front_axle_x_m - self.rear_axle_x_m

    @property
    def cg_x_m(self) -> float:
        """CG position in the car's frame: TORCS places it by the weight split between axles."""
        f = self.front_weight_fraction
        return f * self.front_axle_x_m + (1.0 - f) * self.rear_axle_x_m

    @property
    def cg_to_front_m(self) -> float:
        return self.front_axle_x_m - self.cg_x_m

    @property
    def cg_to_rear_m(self) -> float:
        return self.cg_x_m - self.rear_axle_x_m

    @property
    def yaw_inertia_kgm2(self) -> float:
        """Box formula of TORCS simuv2 SimCarConfig, m (l^2 + w^2) / 12, times the mass
        repartition coefficient: 1150 * 0.62 * (4.52^2 + 1.94^2) / 12 = 1437 kg m^2."""
        return (self.mass_kg * self.mass_repartition_coef
                * (self.body_length_m ** 2 + self.body_width_m ** 2) / 12.0)

    @property
    def magic_c(self) -> float:
        return 2.0 - math.asin(self.tyre_dynamic_friction) * 2.0 / math.pi

    @property
    def magic_b(self) -> float:
        return self.tyre_stiffness / self.magic_c

    @property
    def heave_stiffness_n_m(self) -> float:
        return 4.0 * self.suspension_spring_lbs_in * LBS_PER_IN * self.suspension_bellcrank ** 2

    @property
    def heave_damping_n_s_m(self) -> float:
        return 4.0 * self.suspension_damping_lbs_in_s * LBS_PER_IN * self.suspension_bellcrank ** 2

    def static_axle_load_n(self) -> tuple[float, float]:
        w = self.mass_kg * GRAVITY
        return w * self.front_weight_fraction, w * (1.0 - self.front_weight_fraction)

    def effective_mu(self) -> tuple[float, float]:
        """mu x TORCS load factor at the static wheel load (front, rear)."""
        lf_k = math.log((1.0 - self.load_factor_min) / (self.load_factor_max - self.load_factor_min))
        out = []
        for axle_load, factor in zip(self.static_axle_load_n(), (self.front_grip_factor, self.rear_grip_factor)):
            fz = 0.5 * axle_load
            op_load = 1.2 * fz
            out.append(self.tyre_mu * (self.load_factor_min + (self.load_factor_max - self.load_factor_min)
                                       * math.exp(lf_k * fz / op_load)) * factor)
        return out[0], out[1]

    def brake_max_torque_nm(self) -> tuple[float, float]:
        """Per-wheel brake torque at full pedal (front, rear): TORCS brake.cpp,
        pressure * repartition * piston area * mu * disk radius."""
        p = self.brake_max_pressure_pa
        front = p * self.brake_front_fraction * self.front_brake_piston_area_m2 * self.brake_mu \
            * 0.5 * self.front_brake_disk_diameter_m
        rear = p * (1.0 - self.brake_front_fraction) * self.rear_brake_piston_area_m2 * self.brake_mu \
            * 0.5 * self.rear_brake_disk_diameter_m
        return front, rear

    def total_ratio(self, gear: int) -> float:
        """Wheel-to-engine speed ratio in a gear (-1 reverse, 0 neutral, 1..6)."""
        if gear == 0:
            return 0.0
        g = self.reverse_ratio if gear < 0 else self.gear_ratios[gear - 1]
        return g * self.final_drive

    def engine_torque_nm(self, rpm: float | np.ndarray) -> np.ndarray:
        """Full-load engine torque at ``rpm`` (linear between the car file's points)."""
        return np.interp(rpm, self.torque_curve_rpm, self.torque_curve_nm)

    def kernel_array(self) -> np.ndarray:
        """The flat float64 parameter vector of the kernel (layout: the P_* indices in ``P``)."""
        a = np.zeros(P.SIZE)
        fz_f, fz_r = self.static_axle_load_n()
        mu_f, mu_r = self.effective_mu()
        brk_f, brk_r = self.brake_max_torque_nm()
        a[P.MASS] = self.mass_kg
        a[P.IZ] = self.yaw_inertia_kgm2
        a[P.LF] = self.cg_to_front_m
        a[P.LR] = self.cg_to_rear_m
        a[P.CG_H] = self.cg_height_m
        a[P.YF] = self.front_wheel_y_m
        a[P.YR] = self.rear_wheel_y_m
        a[P.RF] = self.front_tyre_radius_m
        a[P.RR] = self.rear_tyre_radius_m
        a[P.IWF] = self.wheel_inertia_kgm2 + self.front_brake_inertia_kgm2
        a[P.IWR] = self.wheel_inertia_kgm2 + self.rear_brake_inertia_kgm2
        a[P.MF_B] = self.magic_b
        a[P.MF_C] = self.magic_c
        a[P.MF_E] = self.tyre_e_factor
        a[P.MU_F] = mu_f
        a[P.MU_R] = mu_r
        a[P.FZ_F] = fz_f
        a[P.FZ_R] = fz_r
        a[P.ROLL_RES] = self.rolling_resistance
        a[P.K_DRAG] = 0.5 * AIR_DENSITY * self.drag_cx * self.front_area_m2
        a[P.K_LIFT_F] = 0.5 * AIR_DENSITY * self.front_clift * self.front_area_m2
        a[P.K_LIFT_R] = 0.5 * AIR_DENSITY * self.rear_clift * self.front_area_m2
        a[P.IDLE_RPM] = self.idle_rpm
        a[P.LIMITER_RPM] = self.limiter_rpm
        a[P.I_ENGINE] = self.engine_inertia_kgm2
        a[P.ENGINE_BRAKE] = self.engine_brake_fraction
        a[P.SHIFT_TIME] = self.shift_time_s
        a[P.STEER_LOCK] = math.radians(self.steer_lock_deg)
        a[P.STEER_RATE] = math.radians(self.max_steer_speed_deg_s)
        a[P.BRAKE_F] = brk_f
        a[P.BRAKE_R] = brk_r
        a[P.K_HEAVE] = self.heave_stiffness_n_m
        a[P.C_HEAVE] = self.heave_damping_n_s_m
        return a

    def gear_table(self) -> np.ndarray:
        """(8, 2) rows for gears -1..6: total ratio, efficiency (neutral: 0, 0)."""
        t = np.zeros((8, 2))
        t[0] = self.reverse_ratio * self.final_drive, self.reverse_efficiency * self.differential_efficiency
        for g in range(1, 7):
            t[g + 1] = (self.gear_ratios[g - 1] * self.final_drive,
                        self.gear_efficiency[g - 1] * self.differential_efficiency)
        return t

    def torque_table(self) -> np.ndarray:
        """(K, 2) engine curve rows (rpm, N m)."""
        return np.column_stack([np.asarray(self.torque_curve_rpm, float), np.asarray(self.torque_curve_nm, float)])


class P:
    """Indices into ``VehicleParams.kernel_array()``."""

    MASS, IZ, LF, LR, CG_H, YF, YR, RF, RR, IWF, IWR = range(11)
    MF_B, MF_C, MF_E, MU_F, MU_R, FZ_F, FZ_R, ROLL_RES = range(11, 19)
    K_DRAG, K_LIFT_F, K_LIFT_R = range(19, 22)
    IDLE_RPM, LIMITER_RPM, I_ENGINE, ENGINE_BRAKE, SHIFT_TIME = range(22, 27)
    STEER_LOCK, STEER_RATE, BRAKE_F, BRAKE_R, K_HEAVE, C_HEAVE = range(27, 33)
    SIZE = 33
