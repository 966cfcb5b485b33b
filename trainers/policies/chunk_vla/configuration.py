"""Configuration of the chunk_vla policy (sizes chosen for a 2-core CPU; see docs/training.md)."""
from __future__ import annotations

from dataclasses import dataclass, field


@dataclass
class ChunkVLAConfig:
    # Filled from the dataset / env at build time.
    cameras: list[str] = field(default_factory=lambda: ["left", "right"])
    image_size: list[int] = field(default_factory=lambda: [128, 128])  # H, W of the rig
    proprio_dim: int = 0
    action_dim: int = 4
    privileged_dim: int = 0          # >0 enables the privileged-state auxiliary head
    lang_dim: int = 384              # MiniLM embedding
    use_depth: bool = False          # depth as a 4th input channel (rigs with depth)

    # Image encoder: patchify stem, then conv stages (GroupNorm + GELU) each halving the resolution.
    encoder_input: int = 96          # images are resized to this square size first
    stem_stride: int = 4             # 96 -> 24
    encoder_channels: list[int] = field(default_factory=lambda: [32, 64, 128])  # stem, then stages
    token_grid: int = 6              # tokens per camera = token_grid**2 (adaptive avg pool)
    # Spatial-softmax keypoints (0 = off) on the first stage's features: K expected image
    # coordinates per camera. The encoder is shared, so keypoint k tracks the same feature in
    # every view; one token per keypoint holds its (x, y) in all cameras (stereo: disparity).
    keypoints: int = 32

    # Object points (points.py): per-object heatmaps in every camera, triangulated to 3-D with
    # the observed camera parameters; the head gets each object's position relative to the TCP.
    use_points: bool = True
    object_points: list[int] = field(default_factory=list)  # privileged offsets of each object's xyz (from the task)
    base_xyz: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])  # robot base in world (from the robot)
    proprio_tcp: int = -1            # start of the base-frame TCP position in proprio (from the env); -1: none
    goal_command: int = -1           # start of the commanded base-frame goal in proprio (from the env): it
                                     # becomes a point token beside the estimated objects; -1: none
    points_width: int = 32
    point_fine_scale: float = 0.0    # >0: the point tokens also get offset/scale clamped to ±3 (fine alignment
                                     # near the object, where a 1-2 cm error decides the grasp); 0: off
    detach_points: bool = True       # the head learns on the estimates; only the point losses train the module
    image_tokens: bool = False       # the pooled image-token grid in the context (ablation switch; off:
                                     # the head learnt spurious image cues and ignored the object points)

    # The episode's action latency in control steps (``obs["action_latency"]``, told: measured on
    # the bench for a real arm) as a learned offset of the proprio token, one row per value
    # 1..latency_levels-1 (larger values clamp). Row 0 is fixed at zero and the demos have no
    # latency, so imitation leaves the input unused and PPO under actuation randomization learns
    # what to do with it. 0: no input.
    latency_levels: int = 3

    # Fusion + head.
    d_model: int = 128
    n_heads: int = 4
    head: str = "regression"         # action-chunk head; pluggable (see modeling.HEADS)
    head_layers: int = 2
    chunk: int = 16                  # predicted actions per step
    regression_loss: str = "l1"      # l1 | mse
    dropout: float = 0.0

    # Auxiliary losses: weight of each named term (a term runs only when its inputs exist).
    aux_weights: dict[str, float] = field(default_factory=lambda: {"privileged": 0.5, "points2d": 1.0,
                                                                       "points3d": 0.2})
