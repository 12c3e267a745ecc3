"""Layer 2, sensing: each agent's sensors (visibility, ranging noise, clutter), the BEV splat
of their detections, and the perception of a frame (confidence maps, own boxes per type)."""
