"""The dataset and detector pipeline (extras `data`, `train`): data, training, export, evaluation,
release, synth."""
