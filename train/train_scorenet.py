"""Train ROI-ScoreNet / ScoreNet on a generated dataset.

    python train/train_scorenet.py --data DIR --kind roi|scene --out RUN_DIR --seed 0 \
        --epochs 60 --batch 64

Rerunning the same command continues an interrupted run from its latest epoch checkpoint.
The best model (lowest validation RMSE) is RUN_DIR/best.{msgpack,json}, with its validation and
held-out test metrics; load it with ``lgas_jax._src.models.checkpoint.load_checkpoint(RUN_DIR)``.
"""

import os
import sys

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from lgas_jax._src.interface.cli.train import main  # noqa: E402

if __name__ == "__main__":
    main()
