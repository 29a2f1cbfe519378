"""The seed's five-rod benchmark, step by step with the library API.

Run:  python examples/rods5_reduction.py [--out out/rods5_example]

Prints the normalized empirical Hankel values beside the seed's table, the
impulse-response NRMSE of 2-, 4- and 6-state models, and checks that the
CasADi export of the 2-state model reproduces it.
"""

import argparse
from pathlib import Path

import numpy as np

import sailctrl
from sailctrl.gramians import impulse_state
from sailctrl.pipeline import nrmse

parser = argparse.ArgumentParser()
parser.add_argument("--out", default="out/rods5_example")
args = parser.parse_args()
out = Path(args.out)
out.mkdir(parents=True, exist_ok=True)

plant = sailctrl.load_model("rods5")
g = sailctrl.empirical_gramians(plant, t_final=400.0, dt=0.05, magnitudes=[0.4], rotations="pm")
rom2 = sailctrl.balanced_truncation(plant, order=2, gramians=g)
hsv = rom2.hsv / rom2.hsv.sum()
print("normalized Hankel values:", np.round(hsv[:4], 4), " seed: [0.502 0.410 0.019 0.008]")

# impulse of 0.4 N m s at the pin, 300 s of response
x0 = impulse_state(plant, [0.4])
full = sailctrl.simulate(plant, 300.0, dt=0.05, x0=x0)
for k in (2, 4, 6):
    rom = rom2 if k == 2 else sailctrl.balanced_truncation(plant, order=k, gramians=g)
    red = sailctrl.simulate(rom, 300.0, dt=0.05, x0=rom.reduce_state(x0))
    print(f"{k} states: impulse-response NRMSE {100 * nrmse(red.y, full.y)[0]:.2f} %")

# the exported CasADi function is the same mathematics
f = rom2.to_casadi()
z, u = np.array([0.3, -0.2]), np.array([0.1])
xdot, y = f(z, u)
assert np.allclose(np.asarray(xdot).ravel(), rom2.dynamics(0.0, z, u), rtol=0, atol=1e-12)
rom2.save(out)
print(f"saved the 2-state model in {out}; sailctrl.load_rom('{out}') reads it back")
