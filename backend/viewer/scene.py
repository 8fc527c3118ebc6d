"""The battlefield in viser's z = 0 plane, drawn with batched primitives.

Each kind of entity is one scene node whatever its count: the threat zones are one batched
mesh of discs and one of early-warning rings, the sensing ranges one batched mesh of rings,
the targets and the UAVs one batched mesh each (a UAV is a dart turned to its heading), the
fuzzy target positions one point cloud, the assignments one set of line segments. Showing a
frame assigns a few small arrays, and viser sends only the ones that changed. Trajectories are
line segments split into chunks of ``CHUNK`` steps, so a frame rewrites one chunk, never the
whole path: 10 UAVs x 1,000 steps is 16 nodes of 640 segments, one of them touched per frame.
"""

import math

import numpy as np
import numpy.typing as npt
import viser

from backend.viewer.frames import Episode, Floats, Geometry

ROOT = "/battlefield"
CHUNK = 64  # trajectory steps per line-segments node

# Okabe-Ito, the colour-blind-safe palette of swarmdeck.env.render: one colour per UAV, shared
# by its body, its trajectory and its assignment line.
UAV_COLOURS = (
    (0x00, 0x72, 0xB2),  # blue
    (0xD5, 0x5E, 0x00),  # vermillion
    (0x00, 0x9E, 0x73),  # bluish green
    (0xCC, 0x79, 0xA7),  # reddish purple
    (0x56, 0xB4, 0xE9),  # sky blue
    (0x00, 0x00, 0x00),  # black
    (0xE6, 0x9F, 0x00),  # orange
)
TARGET = (0x00, 0xCE, 0xD1)
TARGET_CAPTURED = (0x9E, 0x9E, 0x9E)
FUZZY = (0x00, 0x7C, 0x80)
THREAT = (0xC8, 0x32, 0x28)
WARNING = (0xF0, 0x8C, 0x78)
SENSING = (0x56, 0xB4, 0xE9)
ARENA = (0x55, 0x55, 0x55)

# Heights that keep flat things from fighting over the same depth, bottom to top.
Z_GRID, Z_WARNING, Z_THREAT, Z_SENSING, Z_TARGET = -0.004, 0.000, 0.001, 0.002, 0.003
Z_TRAIL, Z_ASSIGNMENT, Z_FUZZY, Z_UAV = 0.004, 0.005, 0.006, 0.007

#: Layers a user can hide; each maps to the nodes it covers.
LAYERS = ("sensing_ranges", "trajectories", "fuzzy_targets")

Mesh = tuple[Floats, npt.NDArray[np.uint32]]


def disc(radius: float, segments: int = 48) -> Mesh:
    """A flat disc as a triangle fan around its centre."""
    angles = np.linspace(0.0, 2 * math.pi, segments, endpoint=False)
    rim = np.stack([radius * np.cos(angles), radius * np.sin(angles), 0 * angles], axis=1)
    vertices = np.concatenate([np.zeros((1, 3)), rim]).astype(np.float32)
    index = np.arange(segments)
    faces = np.stack([np.zeros(segments, int), 1 + index, 1 + (index + 1) % segments], axis=1)
    return vertices, faces.astype(np.uint32)


def ring(inner: float, outer: float, segments: int = 64) -> Mesh:
    """A flat annulus between two radii."""
    angles = np.linspace(0.0, 2 * math.pi, segments, endpoint=False)
    unit = np.stack([np.cos(angles), np.sin(angles), 0 * angles], axis=1)
    vertices = np.concatenate([inner * unit, outer * unit]).astype(np.float32)
    index = np.arange(segments)
    following = (index + 1) % segments
    faces = np.concatenate(
        [
            np.stack([index, segments + index, segments + following], axis=1),
            np.stack([index, segments + following, following], axis=1),
        ]
    )
    return vertices, faces.astype(np.uint32)


def dart(radius: float) -> Mesh:
    """An arrowhead pointing along +x that fits a UAV's body circle."""
    outline = [(1.3, 0.0), (-0.9, 0.8), (-0.4, 0.0), (-0.9, -0.8)]
    vertices = np.asarray([(radius * x, radius * y, 0.0) for x, y in outline], np.float32)
    return vertices, np.asarray([(0, 1, 2), (0, 2, 3)], np.uint32)


def heading_quaternions(heading: npt.NDArray[np.floating]) -> Floats:
    """(N,) headings in radians to (N, 4) wxyz rotations about +z."""
    half = np.asarray(heading, np.float64) / 2
    zeros = np.zeros_like(half)
    return np.stack([np.cos(half), zeros, zeros, np.sin(half)], axis=1).astype(np.float32)


def lift(xy: npt.NDArray[np.floating], z: float) -> Floats:
    """(..., 2) plane positions to (..., 3) at height z."""
    xy = np.asarray(xy, np.float32)
    return np.concatenate([xy, np.full((*xy.shape[:-1], 1), z, np.float32)], axis=-1)


def linear(colours: npt.ArrayLike) -> npt.NDArray[np.uint8]:
    """sRGB 0-255 colours to the linear 0-255 values viser 1.1.1's client expects for
    per-vertex, per-instance and point colours (it hands them to three.js unconverted, so sRGB
    values would show washed out). Only a line set's single colour is converted by viser."""
    srgb = np.asarray(colours, np.float64) / 255.0
    lin = np.where(srgb <= 0.04045, srgb / 12.92, ((srgb + 0.055) / 1.055) ** 2.4)
    return np.round(lin * 255.0).astype(np.uint8)


def uav_colours(n_uavs: int) -> npt.NDArray[np.uint8]:
    """One linear colour per UAV, cycling through the palette."""
    return linear([UAV_COLOURS[i % len(UAV_COLOURS)] for i in range(n_uavs)])


class Battlefield:
    """The scene nodes of one run, and the frame they show.

    ``configure`` sizes everything for a run; ``show(episode, index)`` draws one frame;
    ``clear`` leaves only the arena (no episode recorded yet). ``nodes`` maps each node's
    name to its handle.
    """

    def __init__(self, scene: viser.SceneApi) -> None:
        self.scene = scene
        self.geometry = Geometry()
        self.nodes: dict[str, viser.SceneNodeHandle] = {}
        self.layers = dict.fromkeys(LAYERS, True)
        self._counts = (-1, -1, -1)
        self._chunks: list[viser.LineSegmentsHandle] = []
        self._filled: list[int] = []  # segments drawn per chunk, per UAV
        self._showing = False
        self._trail: tuple[int, Floats] | None = None  # (episode number, (T-1, N, 2, 3))

    # ------------------------------------------------------------------ building
    def configure(self, geometry: Geometry) -> None:
        """Remove every node and draw the arena for a run of this geometry."""
        for handle in [*self.nodes.values(), *self._chunks]:
            handle.remove()
        self.nodes.clear()
        self._chunks, self._filled, self._trail = [], [], None
        self._counts, self._showing = (-1, -1, -1), False
        self.geometry = geometry
        h = geometry.arena_half_size
        corners = np.asarray([(-h, -h), (h, -h), (h, h), (-h, h)], np.float32)
        border = np.stack([corners, np.roll(corners, -1, axis=0)], axis=1)
        self._add(
            "arena",
            self.scene.add_line_segments(
                f"{ROOT}/arena", lift(border, 0.0), ARENA, thickness=0.008 * h
            ),
        )
        self._add(
            "grid",
            self.scene.add_grid(
                f"{ROOT}/grid",
                width=2 * h,
                height=2 * h,
                plane="xy",
                cell_size=h / 5,
                section_size=h,
                cell_color=(225, 225, 225),
                section_color=(190, 190, 190),
                shadow_opacity=0.0,
                position=(0.0, 0.0, Z_GRID),
            ),
        )

    def _add(self, key: str, handle: viser.SceneNodeHandle) -> None:
        self.nodes[key] = handle

    def _batched(
        self,
        key: str,
        mesh: Mesh,
        count: int,
        z: float,
        colours: npt.NDArray[np.uint8],
        opacity: float | None = None,
    ) -> None:
        if key in self.nodes:
            self.nodes.pop(key).remove()
        if count == 0:  # nothing of this kind in the run: no node
            return
        vertices, faces = mesh
        self._add(
            key,
            self.scene.add_batched_meshes_simple(
                f"{ROOT}/{key}",
                vertices,
                faces,
                batched_wxyzs=np.tile(np.asarray([1.0, 0.0, 0.0, 0.0], np.float32), (count, 1)),
                batched_positions=np.zeros((count, 3), np.float32) + np.float32(z),
                batched_colors=colours,
                batched_opacities=np.ones(count, np.float32),
                opacity=opacity,
                lod="off",
                side="double",
                material="toon3",
                cast_shadow=False,
                receive_shadow=False,
            ),
        )

    def _build(self, n_uavs: int, n_targets: int, n_threats: int) -> None:
        """(Re)create the nodes whose instance count is the number of entities."""
        g = self.geometry
        colours = uav_colours(n_uavs)
        threat = disc(g.threat_radius)
        self._batched("threat_zones", threat, n_threats, Z_THREAT, linear(THREAT), 0.9)
        warning = ring(g.threat_radius, g.threat_radius + max(g.warning_margin, 1e-4))
        self._batched("warning_rings", warning, n_threats, Z_WARNING, linear(WARNING), 0.6)
        band = max(0.006 * g.arena_half_size, 0.02 * g.sensing_range)
        sensing = ring(max(g.sensing_range - band, 0.0), g.sensing_range)
        self._batched("sensing_ranges", sensing, n_uavs, Z_SENSING, linear(SENSING), 0.7)
        self._batched("targets", disc(g.target_radius), n_targets, Z_TARGET, linear(TARGET))
        self._batched("uavs", dart(g.uav_radius), n_uavs, Z_UAV, colours)
        for key in ("fuzzy_targets", "assignments"):
            if key in self.nodes:
                self.nodes.pop(key).remove()
        for chunk in self._chunks:  # sized for the old number of UAVs
            chunk.remove()
        self._chunks, self._filled, self._trail = [], [], None
        if n_targets:
            self._add(
                "fuzzy_targets",
                self.scene.add_point_cloud(
                    f"{ROOT}/fuzzy_targets",
                    np.zeros((n_targets, 3), np.float32),
                    linear(FUZZY),
                    point_size=0.35 * g.target_radius,
                    point_shape="diamond",
                    precision="float32",
                    point_shading="flat",
                ),
            )
            self._add(
                "assignments",
                self.scene.add_line_segments(
                    f"{ROOT}/assignments",
                    np.zeros((n_uavs, 2, 3), np.float32),
                    segment_colours(colours),
                    thickness=0.12 * g.uav_radius,
                ),
            )
        self._counts = (n_uavs, n_targets, n_threats)

    # ------------------------------------------------------------------ drawing
    def show(self, episode: Episode, index: int) -> None:
        """Draw frame ``index`` of ``episode``: entities where they are, paths so far."""
        counts = (episode.n_uavs, episode.n_targets, episode.n_threats)
        if counts != self._counts:
            self._build(*counts)
        index = min(max(index, 0), episode.length - 1)
        nodes = self.nodes
        threats = episode.threat_pos[index]
        self._place("threat_zones", lift(threats, Z_THREAT))
        self._place("warning_rings", lift(threats, Z_WARNING))
        uav_xy = episode.uav_pos[index]
        self._place("sensing_ranges", lift(uav_xy, Z_SENSING))
        self._place("uavs", lift(uav_xy, Z_UAV), heading_quaternions(episode.uav_heading[index]))
        targets = nodes.get("targets")
        if isinstance(targets, viser.BatchedMeshHandle):
            alive = episode.target_alive[index]
            targets.batched_positions = lift(episode.target_pos[index], Z_TARGET)
            targets.batched_colors = np.where(
                alive[:, None], linear(TARGET), linear(TARGET_CAPTURED)
            ).astype(np.uint8)
            targets.batched_opacities = np.where(alive, 1.0, 0.35).astype(np.float32)
        fuzzy = nodes.get("fuzzy_targets")
        if isinstance(fuzzy, viser.PointCloudHandle):
            fuzzy.points = lift(episode.fuzzy_target_pos[index], Z_FUZZY)
        assignments = nodes.get("assignments")
        if isinstance(assignments, viser.LineSegmentsHandle):
            goal = episode.fuzzy_target_pos[index][episode.assignment[index]]
            assignments.points = lift(np.stack([uav_xy, goal], axis=1), Z_ASSIGNMENT)
        self._show_trail(episode, index)
        self._showing = True
        self._apply_visibility()

    def _place(self, key: str, positions: Floats, wxyzs: Floats | None = None) -> None:
        handle = self.nodes.get(key)
        if not isinstance(handle, viser.BatchedMeshHandle):
            return  # no entity of this kind in the run
        handle.batched_positions = positions
        if wxyzs is not None:
            handle.batched_wxyzs = wxyzs

    def _show_trail(self, episode: Episode, index: int) -> None:
        """Segments of steps [0, index) of every UAV's path, chunk by chunk. A chunk's unused
        segments collapse onto the UAV's current position, so a chunk's shape never changes
        and a frame rewrites only the chunk that holds it (viser skips unchanged arrays)."""
        if self._trail is None or self._trail[0] != episode.number:
            path = lift(episode.uav_pos, Z_TRAIL)  # (T, N, 3)
            self._trail = (episode.number, np.stack([path[:-1], path[1:]], axis=2))
        segments = self._trail[1]  # (T-1, N, 2, 3)
        n_uavs = episode.n_uavs
        colours = np.tile(segment_colours(uav_colours(n_uavs)), (CHUNK, 1, 1))
        while len(self._chunks) < -(-len(segments) // CHUNK):
            self._chunks.append(
                self.scene.add_line_segments(
                    f"{ROOT}/trajectories/{len(self._chunks):03d}",
                    np.zeros((CHUNK * n_uavs, 2, 3), np.float32),
                    colours,
                    thickness=0.25 * self.geometry.uav_radius,
                    visible=False,
                )
            )
        here = lift(episode.uav_pos[index], Z_TRAIL)  # (N, 3)
        self._filled = []
        for c, chunk in enumerate(self._chunks):
            start = c * CHUNK
            filled = min(max(index - start, 0), CHUNK, max(len(segments) - start, 0))
            self._filled.append(filled)
            if filled == 0:
                continue
            block = np.broadcast_to(here[None, :, None, :], (CHUNK, n_uavs, 2, 3)).copy()
            block[:filled] = segments[start : start + filled]
            chunk.points = block.reshape(CHUNK * n_uavs, 2, 3)

    def clear(self) -> None:
        """Hide everything but the arena: the run has no recorded episode yet."""
        self._showing = False
        self._apply_visibility()

    def set_layer(self, layer: str, visible: bool) -> None:
        """Show or hide one of ``LAYERS`` (fuzzy_targets covers the assignment lines too)."""
        if layer not in self.layers:
            raise KeyError(f"unknown layer {layer!r}; known: {', '.join(LAYERS)}")
        self.layers[layer] = visible
        self._apply_visibility()

    def _apply_visibility(self) -> None:
        layer_of = {"assignments": "fuzzy_targets"}
        for key, handle in self.nodes.items():
            if key in ("arena", "grid"):
                continue
            layer = layer_of.get(key, key)
            handle.visible = self._showing and self.layers.get(layer, True)
        trail = self._showing and self.layers["trajectories"]
        for chunk, filled in zip(self._chunks, self._filled, strict=False):
            chunk.visible = trail and filled > 0
        for chunk in self._chunks[len(self._filled) :]:
            chunk.visible = False

    @property
    def trajectory_chunks(self) -> list[viser.LineSegmentsHandle]:
        return list(self._chunks)


def segment_colours(colours: npt.NDArray[np.uint8]) -> npt.NDArray[np.uint8]:
    """(N, 3) colours to the (N, 2, 3) colours of one segment per UAV."""
    return np.repeat(colours[:, None, :], 2, axis=1)
