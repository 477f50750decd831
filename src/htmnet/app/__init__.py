"""The entry layer: Hydra configs turned into training, evaluation and real-frame runs (train.py, eval.py)."""
