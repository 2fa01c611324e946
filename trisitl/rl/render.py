"""``render_mode="rgb_array"``: a frame of the flight drawn with matplotlib (Agg) into a numpy array.

Three panels: the path from above (east right, north up) and from the side (north right, up up),
each with the task's reference (the trajectory, the waypoints or the hover point) and the vehicle
at scale; and the vehicle close up in 3-D (east, north, up): its two arms (the tail boom to rotor
1 and the cross arm of rotors 2 and 3), the rotor discs with rotor 1's tilted by the tail servo,
and each rotor's thrust as an arrow. No window, no pyplot state: a figure of its own per renderer.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

PROP_RADIUS = 0.127  # m: a 10-inch propeller, the shipped airframe's
THRUST_ARROW = 0.04  # m of arrow per N of rotor thrust
WIDTH, HEIGHT, DPI = 960, 320, 80


@dataclass(frozen=True)
class Scene:
    """What one frame shows. Positions NED (m); ``R`` body FRD to NED."""

    t: float
    path: np.ndarray  # (N, 3) the vehicle's positions so far
    R: np.ndarray  # (3, 3)
    rotor_speeds: tuple[float, float, float]  # rpm
    servo_angle: float  # rad
    l1: float
    l2: float
    l3: float
    c_T: float  # N / rpm^2
    target: np.ndarray  # (3,) the reference now
    reference: np.ndarray | None = None  # (M, 3) the whole reference path, when there is one
    waypoints: np.ndarray | None = None  # (K, 3)
    waypoint_index: int = 0  # the waypoint flown to (those before it are reached)
    title: str = ""


def vehicle_geometry(s: Scene) -> dict[str, np.ndarray]:
    """The drawing's pieces in NED, about the vehicle's position: the arms' polyline, each rotor's
    disc (a closed polyline) and its thrust arrow (start, end)."""
    R, p = np.asarray(s.R, float), np.asarray(s.path[-1], float)
    a = s.servo_angle
    rotors = np.array([[s.l1, 0.0, 0.0], [-s.l2, s.l3, 0.0], [-s.l2, -s.l3, 0.0]])
    # rotor axes (the thrust acts along -n): rotor 1 tilted about body x by the servo
    normals = np.array([[0.0, math.sin(a), -math.cos(a)], [0.0, 0.0, -1.0], [0.0, 0.0, -1.0]])
    arms = np.array([rotors[0], [0.0, 0.0, 0.0], [-s.l2, 0.0, 0.0], rotors[1], rotors[2]])
    out = {"arms": p + arms @ R.T}
    phi = np.linspace(0.0, 2.0 * math.pi, 25)
    for i in range(3):
        n = normals[i]
        u = np.array([1.0, 0.0, 0.0])  # every rotor axis is normal to body x
        v = np.cross(n, u)
        disc = rotors[i] + PROP_RADIUS * (np.outer(np.cos(phi), u) + np.outer(np.sin(phi), v))
        out[f"disc{i + 1}"] = p + disc @ R.T
        thrust = s.c_T * s.rotor_speeds[i] ** 2
        out[f"thrust{i + 1}"] = p + np.array([rotors[i], rotors[i] - THRUST_ARROW * thrust * n]) @ R.T
    return out


class Renderer:
    """One figure, its artists made at the first frame and moved at every frame after (a frame
    costs the drawing, not the building of axes and ticks)."""

    def __init__(self):
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure

        self.fig = Figure(figsize=(WIDTH / DPI, HEIGHT / DPI), dpi=DPI)
        self.canvas = FigureCanvasAgg(self.fig)
        top = self.fig.add_axes((0.05, 0.13, 0.27, 0.74))
        side = self.fig.add_axes((0.39, 0.13, 0.27, 0.74))
        # the two views of the path: (horizontal, vertical) of NED as (east, north) and (north, up)
        self.views = (
            (top, lambda x: (x[..., 1], x[..., 0]), ("east (m)", "north (m)")),
            (side, lambda x: (x[..., 0], -x[..., 2]), ("north (m)", "up (m)")),
        )
        self.vehicle = self.fig.add_axes((0.68, 0.02, 0.31, 0.9), projection="3d")
        self.artists: list[dict] = []

    def _build(self, s: Scene) -> None:
        for ax, _, names in self.views:
            a = {
                "reference": ax.plot([], [], color="0.6", ls="--", lw=1, label="reference")[0],
                "reached": ax.plot([], [], "o", mfc="none", mec="tab:green", label="reached")[0],
                "waypoints": ax.plot([], [], "o", color="tab:orange", label="waypoints")[0],
                "path": ax.plot([], [], color="tab:blue", lw=1.2, label="path")[0],
                "target": ax.plot([], [], marker="x", color="tab:red", ms=8, mew=2, ls="", label="target")[0],
                "arms": ax.plot([], [], color="k", lw=1.5)[0],
            }
            for i in (1, 2, 3):
                a[f"disc{i}"] = ax.plot([], [], color="tab:purple", lw=0.8)[0]
            ax.set_aspect("equal")
            ax.set_xlabel(names[0], fontsize=8)
            ax.set_ylabel(names[1], fontsize=8)
            ax.tick_params(labelsize=7)
            ax.grid(True, lw=0.3)
            self.artists.append(a)
        top = self.views[0][0]
        shown = ("path", "target") + (("reference",) if s.reference is not None else ())
        shown += ("waypoints", "reached") if s.waypoints is not None else ()
        top.legend(handles=[self.artists[0][k] for k in shown], fontsize=6, loc="upper right")
        ax = self.vehicle
        v = {"arms": ax.plot([], [], [], color="k", lw=2.5)[0]}
        for i in (1, 2, 3):
            color = "tab:red" if i == 1 else "tab:blue"
            v[f"disc{i}"] = ax.plot([], [], [], color=color, lw=1.2)[0]
            v[f"thrust{i}"] = ax.plot([], [], [], color=color, lw=1.0)[0]
        r = 1.3 * max(s.l1, s.l2 + PROP_RADIUS, s.l3 + PROP_RADIUS)
        ax.set_xlim(-r, r)
        ax.set_ylim(-r, r)
        ax.set_zlim(-r, r)
        ax.set_box_aspect((1, 1, 1))
        ax.view_init(elev=22, azim=-60)
        ax.set_xticks([])
        ax.set_yticks([])
        ax.set_zticks([])
        ax.set_xlabel("east", fontsize=7, labelpad=-12)
        ax.set_ylabel("north", fontsize=7, labelpad=-12)
        ax.set_zlabel("up", fontsize=7, labelpad=-12)
        self.artists.append(v)

    def frame(self, s: Scene) -> np.ndarray:
        """The frame, (HEIGHT, WIDTH, 3) uint8."""
        if not self.artists:
            self._build(s)
        g = vehicle_geometry(s)
        everything = [s.path, s.target[None, :]] + [x for x in (s.reference, s.waypoints) if x is not None]
        for (ax, hv, _), a in zip(self.views, self.artists):
            if s.reference is not None:
                a["reference"].set_data(*hv(s.reference))
            if s.waypoints is not None:
                done = np.arange(len(s.waypoints)) < s.waypoint_index
                a["reached"].set_data(*hv(s.waypoints[done]))
                a["waypoints"].set_data(*hv(s.waypoints[~done]))
            a["path"].set_data(*hv(s.path))
            a["target"].set_data(*(np.atleast_1d(c) for c in hv(s.target)))
            for k in ("arms", "disc1", "disc2", "disc3"):
                a[k].set_data(*hv(g[k]))
            h, v = hv(np.concatenate(everything))
            ch, cv = 0.5 * (h.max() + h.min()), 0.5 * (v.max() + v.min())
            half = max(1.0, 0.55 * max(h.max() - h.min(), v.max() - v.min()))
            ax.set_xlim(ch - half, ch + half)
            ax.set_ylim(cv - half, cv + half)
        self.views[0][0].set_title(s.title or "from above", fontsize=9)
        self.views[1][0].set_title(f"from the side, t = {s.t:.2f} s", fontsize=9)
        p = np.asarray(s.path[-1], float)
        for k, line in self.artists[2].items():  # NED about the vehicle -> (east, north, up), right-handed
            d = g[k] - p
            line.set_data_3d(d[:, 1], d[:, 0], -d[:, 2])
        w = s.rotor_speeds
        self.vehicle.set_title(
            f"tail {math.degrees(s.servo_angle):+.1f} deg, rotors {w[0]:.0f} / {w[1]:.0f} / {w[2]:.0f} rpm",
            fontsize=8,
        )
        self.canvas.draw()
        return np.asarray(self.canvas.buffer_rgba())[..., :3].copy()

    def close(self) -> None:
        self.fig.clear()
        self.artists = []
