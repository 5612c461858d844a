"""Hull forces the grey-box model lacks: speed-dependent sway and yaw damping (a plug-in plant effect).

A hull moving ahead at ``u`` damps sway and yaw more than at rest (the lift of the hull as a low
aspect-ratio wing, and the cross-flow it sees): ``Y = -Y_uv |u| v`` and ``N = -N_ur |u| r``; sideways
motion costs surge (``X = -X_vv v^2``). None of these is in ``M nu_dot + C(nu) nu + D nu + Dq |nu| nu``:
`examples/plants/hull.json` is the Roboat with them, the plant on which `asvctl identify --residual mlp`
is measured (docs/identification.md). Forces are held over a control step, like the wind.
"""

from dataclasses import dataclass

import numpy as np

from asvctl.effects import PlantEffect


@dataclass(frozen=True)
class SpeedDampingSettings:
    yuv: float = 40.0  # [kg/m]: at u = 0.3 m/s, 12 kg/s of sway damping beside the Roboat's linear 8
    nur: float = 6.0  # [kg m]: at u = 0.3 m/s, 1.8 kg m^2/s of yaw damping beside the linear 1.35
    xvv: float = 20.0  # [kg/m]


class SpeedDamping(PlantEffect):
    name = "speed-damping"
    Settings = SpeedDampingSettings

    def force(self, q, f):
        s = self.settings
        u, v, r = q[3], q[4], q[5]
        return np.stack([-s.xvv * v * v, -s.yuv * np.abs(u) * v, -s.nur * np.abs(u) * r])
