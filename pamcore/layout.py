"""Slots of the packed float64 parameter vector that the compiled kernels read.

The frozen dataclasses (valve, muscle, arm, plant) are the interface; `PlantParams.pack()`
writes them into one vector so that numba kernels take a single array argument.
"""

# air and valve
P_ATM = 0
P_SUPPLY_ABS = 1
GAS_R = 2
TEMPERATURE = 3
GAMMA = 4
CD = 5
A_MAX = 6
LEAK_FRACTION = 7
# muscle
N_PAM = 8
L0 = 9
R0 = 10
T0 = 11
BRAID_B = 12
TURNS_N = 13
V_BLADDER = 14
E_RUBBER = 15
V_DEAD = 16
EXT_BRACKET = 17
EXT_ELASTIC = 18
FORCE_SCALE = 19
P_LOW_DEFICIT = 20
P_LOW_THRESHOLD = 21
HYSTERESIS_RATE = 22
# arm
M_ARM = 23
L_ARM = 24
L_COM = 25
I_Z = 26
CRANK_A = 27
CRANK_BETA = 28
GUIDE_E = 29
GUIDE_H = 30
VISCOUS_B = 31
COULOMB_TAU = 32
COULOMB_RATE = 33
STOP_LOW = 34
STOP_HIGH = 35
STOP_K = 36
STOP_C = 37
GRAVITY = 38
TENDON_L0 = 39
# air thermodynamics of eq 3
ALPHA_IN = 40
ALPHA_OUT = 41
ALPHA_VOLUME = 42
# valve area table: count, then the |u| breakpoints, then the area fractions
TABLE_COUNT = 43
TABLE_START = 44
TABLE_MAX = 32
# derived once when packing, so the kernels multiply where the equations divide and do not redo, four
# times a step, what the parameters fix (the same values to round-off)
DERIVED_START = TABLE_START + 2 * TABLE_MAX
GAS_ROOT = DERIVED_START  # sqrt(2 / (R T))
GAS_CRITICAL = DERIVED_START + 1  # critical pressure ratio
GAS_CHOKED = DERIVED_START + 2  # C2 of eq 2
INV_GAMMA = DERIVED_START + 3
GAMMA_FACTOR = DERIVED_START + 4  # gamma / (gamma - 1)
INV_2PI_N = DERIVED_START + 5  # 1 / (2 pi N)
INV_4PI_N2 = DERIVED_START + 6  # 1 / (4 pi N^2)
BLADDER_OVER_PI = DERIVED_START + 7  # V_b / pi
INV_L0 = DERIVED_START + 8
INV_P_LOW_THRESHOLD = DERIVED_START + 9
INV_HYSTERESIS_RATE = DERIVED_START + 10
INV_COULOMB_RATE = DERIVED_START + 11
SIN_BETA = DERIVED_START + 12
COS_BETA = DERIVED_START + 13
# hysteresis with memory (pamcore.hysteresis): element count, and the travel between branches [m] (0: off)
HYST_ELEMENTS = DERIVED_START + 14
HYST_TRAVEL = DERIVED_START + 15
SIZE = DERIVED_START + 16
