"""SMPL body model layer: file discovery, chumpy-free loading, batched forward, the process's one model per file
(:mod:`.registry`), and pmmd's stand-in.

Names are imported on first use (PEP 562), so ``from pmmd.body import BodyModelError`` does not import torch
(command-line ``--help`` stays fast)."""

from __future__ import annotations

from pmmd.lazy import lazy_namespace

_WHERE = {
    "BodyModelError": "files", "convert_to_npz": "files", "find_kid_template": "files", "find_model_file": "files",
    "read_model_file": "files", "read_kid_template": "files", "BodyModel": "model", "load_body_model": "model",
    "standin_body_model": "model", "body_model": "registry", "gendered_model": "registry",
    "UnsafePickleError": "safe_pickle", "load_model_pickle": "safe_pickle", "STANDIN_NAME": "standin",
    "standin_dir": "standin", "write_standin": "standin",
}
__all__ = sorted(_WHERE)
__getattr__, __dir__ = lazy_namespace(__name__, _WHERE)
