"""The language-aligned image tower (ITP): the fixture's stand-in for CLIP, trained LiT-style against the locked
sentence encoder, or CLIP ViT-B/16 loaded from a local open_clip checkpoint at paper scale."""
