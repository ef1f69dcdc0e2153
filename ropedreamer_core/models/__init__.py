"""Learned rope dynamics models: RopeDreamer RSSM, its normalisation and checkpoints."""
