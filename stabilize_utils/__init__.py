"""What the experiment scripts share that is not the experiment: CLI errors and checks, run folders, checkpoints,
the physics thread pool, the numerics signature, video and the record readers (CleanRL's cleanrl_utils/)."""

import os

ASSETS = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "assets")  # the MJCF models
