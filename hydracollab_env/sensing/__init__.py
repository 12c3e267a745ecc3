"""Layer 3, sensing: each agent's sensors (visibility, ranging noise, clutter), the BEV splat
of their detections, the perception of a frame (confidence maps, own boxes per type), and a
scene bank's perception stored beside it."""
