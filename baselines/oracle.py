"""``oracle``: PRIVILEGED. Reads the ground truth and the agents' raw detections
(through the env it is given), so it is not a deployable policy: it marks the best
trade-off reachable in this environment.

For each agent, the objects it misses are the ground-truth boxes in its grid that
none of its own detections covers at IoU >= ``iou``. For each missed object:

- if the agent has no detection near it at all and a peer in range has a final
  detection of it at IoU >= ``iou``, the cell of that box is marked late (one box,
  ``D_b`` floats: the cheapest fix; where the agent has a poor box of its own,
  NMS would keep whichever scores higher, so features are sent instead);
- otherwise the (peer, feature type) whose sensors' best raw detection of it has
  the highest IoU is requested, in the 3x3 cells around the object's centre
  (grown by ``margin``), as intermediate features.

Nothing else is sent.
"""

from __future__ import annotations

import numpy as np

from baselines.protocol import INTERMEDIATE, LATE, action, peer_mask, shape_of
from hydracollab_env.config import SENSOR_KINDS, V2X_TYPES
from hydracollab_env.reward.scoring import in_roi
from hydracollab_env.world.boxes import rotated_iou


class Oracle:
    """Needs the env (``make("oracle", env=env)``); reads its current frame."""

    name = "oracle"

    privileged = True

    def __init__(
        self, env=None, iou: float = 0.7, margin: int = 0, feature_types: tuple = V2X_TYPES, seed: int | None = None
    ):
        if env is None:
            raise ValueError("oracle: needs env= (it reads the env's ground truth; it is privileged)")
        self.env = env.unwrapped if hasattr(env, "unwrapped") else env
        self.iou, self.margin = float(iou), int(margin)

    def reset(self, seed: int | None = None) -> None:
        pass

    @classmethod
    def pareto_points(cls, feature_types: tuple, quick: bool, scenario: str = "v2xr") -> list:
        return [{"iou": v} for v in ((0.7, 0.9) if quick else (0.6, 0.7, 0.8, 0.9))]

    def act(self, observations: dict[str, dict]) -> dict[str, dict]:
        env = self.env
        state, cfg = env.frame_state, env.config
        perc, geo = state.perception, state.geometry
        det = perc.detections
        type_sensors = [[SENSOR_KINDS.index(s) for s in cfg.type_sensors[t]] for t in cfg.feature_types]
        out = {}
        for i, agent in enumerate(env.possible_agents):
            if agent not in observations:
                continue
            obs = observations[agent]
            p_n, t_n, h, w = shape_of(obs)
            req = np.zeros((p_n, t_n), dtype=bool)
            regions = np.zeros((p_n, h, w), dtype=np.int64)
            gt = state.ground_truth[i]
            own = in_roi(perc.local_boxes[i], perc, i)
            overlap = rotated_iou(gt, own).max(axis=1) if len(own) and len(gt) else np.zeros(len(gt))
            missed = gt[overlap < self.iou]
            unseen = overlap[overlap < self.iou] < 0.1
            grid = perc.grids[i]
            if len(missed):  # late where a peer's own box already gets it right
                for p, j in enumerate(geo.slots[i]):
                    theirs = perc.local_boxes[j]
                    if not geo.live[i, p] or not len(theirs) or not len(missed):
                        continue
                    q = rotated_iou(missed, theirs)
                    hit = (q.max(axis=1) >= self.iou) & unseen
                    for k in np.nonzero(hit)[0]:
                        r, c = grid.cell_of(theirs[int(np.argmax(q[k])) : int(np.argmax(q[k])) + 1, :2])
                        if 0 <= r[0] < h and 0 <= c[0] < w and regions[p, r[0], c[0]] == 0:
                            regions[p, r[0], c[0]] = LATE
                    missed, unseen = missed[~hit], unseen[~hit]
            if len(missed):
                best = np.full(len(missed), -1.0)
                pick = np.full((len(missed), 2), -1)
                for p, j in enumerate(geo.slots[i]):
                    if not geo.live[i, p]:
                        continue
                    for t, sensors in enumerate(type_sensors):
                        if not perc.type_available[j, t]:
                            continue
                        boxes = det.boxes[(det.agent == j) & np.isin(det.sensor, sensors)]
                        if not len(boxes):
                            continue
                        q = rotated_iou(missed, boxes).max(axis=1)
                        better = q > best
                        best[better] = q[better]
                        pick[better] = (p, t)
                for k in np.nonzero(best >= min(self.iou, 0.5))[0]:
                    p, t = pick[k]
                    req[p, t] = True
                    r, c = grid.cell_of(missed[k : k + 1, :2])
                    reach = 1 + self.margin
                    regions[p, max(r[0] - reach, 0) : r[0] + reach + 1, max(c[0] - reach, 0) : c[0] + reach + 1] = (
                        INTERMEDIATE
                    )
            out[agent] = action(req, regions, peer_mask(obs))
        return out
