"""The procedural driving world: urban / highway scenes, radar and LiDAR simulation, labels.

    from core.sources.synthetic import make_sequence
    seq = make_sequence("urban", seed=0, duration_s=20.0, rig="paper8", lidar_beams=32)

Modules: road (centreline, ground), scene (static boxes), actors (road users), ego (trajectory),
rigs (sensor layouts), radar (measurement model) with scatterers (scattering centres) and occlusion
(line of sight), raycast + lidar (LiDAR), labels (boxes, drivable area), world (assembly), sequence
(the Sequence and its cache). See docs/synthetic.md.
"""

from core.sources.synthetic.rigs import RIGS
from core.sources.synthetic.sequence import SyntheticSequence, make_sequence
from core.sources.synthetic.world import SCENARIOS

__all__ = ["make_sequence", "SyntheticSequence", "SCENARIOS", "RIGS"]
