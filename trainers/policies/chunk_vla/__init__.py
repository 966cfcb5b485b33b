"""chunk_vla: compact vision-language-action policy with an action-chunk head."""
from s2r.trainers.policies import POLICIES, PolicySpec
from s2r.trainers.policies.chunk_vla.configuration import ChunkVLAConfig
from s2r.trainers.policies.chunk_vla.modeling import ChunkVLA

POLICIES.register("chunk_vla")(PolicySpec("chunk_vla", ChunkVLAConfig, ChunkVLA))

__all__ = ["ChunkVLA", "ChunkVLAConfig"]
