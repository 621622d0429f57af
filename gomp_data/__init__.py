"""gomp-data: graspable sets for grasp-oriented non-prehensile manipulation.

The library holds geometry, assets, grasps, references and shards; it never prints.
"""

__version__ = "0.1.0"
