import torch

from s2r.language import EMBED_DIM, embed_instructions


def test_embeddings_offline_normalised_and_semantic(tmp_path, monkeypatch):
    monkeypatch.setenv("HF_HUB_OFFLINE", "1")
    e = embed_instructions(["pick up the cube", "lift the cube", "stack the red cube on the green one",
                            "pick up the cube"], use_disk_cache=False)
    assert e.shape == (4, EMBED_DIM)
    assert torch.allclose(e.norm(dim=-1), torch.ones(4), atol=1e-5)
    assert torch.equal(e[0], e[3])
    sim = e @ e.T
    assert sim[0, 1] > sim[0, 2]  # paraphrases are closer than a different task
