"""``python -m negobs.cli``: the ``negobs`` command (torch.distributed.run starts it so)."""

from negobs.cli import run

run()
