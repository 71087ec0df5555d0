"""The evaluation loop (pmmd.evaluate.engine.run): how images are grouped into body-model forwards."""

from pmmd.evaluate.engine import run


class _Recorder:
    """An evaluator that records how many images and predicted persons each add_batch call gets."""

    def __init__(self):
        self.calls, self.out = [], "collected"

    def add_batch(self, items):
        self.calls.append((len(items), sum(len(p or ()) for _, p in items)))


def test_a_forward_holds_at_most_about_max_persons_predictions():
    rec = _Recorder()
    items = [({"source": f"{i}"}, [{}] * 300) for i in range(40)] + [({"source": "none"}, None)]
    seen = []
    assert run(items, rec, seen.append, batch=16, max_persons=1000) == "collected"
    assert rec.calls == [(4, 1200)] * 10 + [(1, 0)]  # flushed once a chunk reaches 1000 persons, not at 16 images
    assert sum(seen) == len(items)
    rec = _Recorder()
    run([({"source": f"{i}"}, []) for i in range(20)], rec, batch=16)
    assert rec.calls == [(16, 0), (4, 0)]
