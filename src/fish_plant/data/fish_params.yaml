# One parameter file for every block (plant, observer, controller, nodes).
# SI units. The source of each value is in src/fish_plant/params.py and docs/parameters.md.
rho: 1025.0          # kg/m^3, sea water (offshore setting of the paper)
mass: 3.68           # kg, Table 1
length: 0.45         # m, Table 1
width: 0.08          # m, Table 1
height: 0.195        # m, from neutral buoyancy of a spheroid l x w x h holding 3.68 kg
izz: 0.0123          # kg m^2, Table 1
ixx: 0.0019          # kg m^2, Table 1 (unused in 3-DOF)
iyy: 0.042           # kg m^2, Table 1 (unused in 3-DOF)
fin_area: 0.0062     # m^2, Table 1
tail_length: 0.258   # m, Table 1 "equivalent cylindrical length of the tail" = L of Eq 36-43
tail_mass: 0.98      # kg, Table 1 (informational; included in mass)
# added mass, Lamb's coefficients of a prolate spheroid of axis ratio 3.6
x_udot: 0.36         # kg     (k1 = 0.098)
y_vdot: 3.08         # kg     (k2 = 0.837)
n_rdot: 0.0229       # kg m^2 (k' = 0.57 times the spheroid's displaced yaw inertia)
# damping, force = -(D_L + D_Q(|nu|)) nu
x_u: 0.10            # kg/s, laminar skin friction linearised at cruise
x_uu: 4.9            # kg/m, 1/2 rho C_D A_front, C_D = 0.8 with swimming drag augmentation
y_v: 2.5             # kg/s, lift of caudal fin (2.0) plus body (0.5) at cruise speed
y_vv: 34.0           # kg/m, cross-flow drag 1/2 rho C_D A_lat, C_D = 1.0
y_r: 0.0            # kg m/s, sway-yaw coupling of the fin lift not modelled (see docs)
n_v: 0.0            # kg m/s, idem
n_r: 0.10           # kg m^2/s, flapping fin (35 % of steady lift) plus body
n_rr: 0.25           # kg m^2, cross-flow drag of the rotating body
# caudal fin (Section 3.4)
delta_a: 0.7853981633974483   # rad, pi/4, Section 3.4
c_t: 0.10            # m, CoM to peduncle joint (assumed: 0.192 m front body, CoM 0.09 m from nose)
fin_depth: 0.10      # m, fin span d of m_t = rho pi d^2 / 4: sqrt(AR S_cf), AR = 1.6
k_t: 0.0            # -, thrust efficiency K_t of Eq 2; 0 here means "calibrate", see params.py
cruise_speed: 0.125  # m/s, target of the K_t calibration (Fig. 9: 0.05-0.15 m/s)
f_max: 3.3           # Hz, Fig. 11 saturation (NOTES.md)
f_min: 0.0           # Hz, the tail may stop
bias_max: 0.7853981633974483  # rad, pi/4, Section 3.4 and Fig. 11
f_slew: 10.0         # Hz/s, servo: frequency change rate (assumed)
bias_slew: 2.0       # rad/s, servo: bias change rate on top of the beat (assumed)
plant_dt: 0.002      # s, RK4 sub-step: 150 steps per tail beat at 3.3 Hz
