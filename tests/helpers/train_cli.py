"""``pmmd-train`` with the tests' ``tiny`` model builder registered: ``python -m tests.helpers.train_cli ARGS`` (or
``torchrun ... -m tests.helpers.train_cli``) for training runs in a child process."""

import sys

import tests.helpers.train  # noqa: F401  (registers the model builder 'tiny')
from pmmd.cli.train import main

if __name__ == "__main__":
    sys.exit(main())
