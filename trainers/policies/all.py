"""Imported on the first POLICIES lookup: each import registers one policy."""
import s2r.trainers.policies.chunk_vla  # noqa: F401
