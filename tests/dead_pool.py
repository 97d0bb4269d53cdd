"""A process pool whose every worker is killed (out of memory, ``kill -9``): each submitted call's
future holds :class:`BrokenProcessPool`. Patched in for ``ProcessPoolExecutor`` by the tests that show a
dead worker costs only the parallelism (tests/test_jobs.py, tests/test_frames_on_workers.py)."""
from concurrent.futures import Future
from concurrent.futures.process import BrokenProcessPool


class DeadPool:
    def __init__(self, *args, **kwargs):
        pass

    def submit(self, *args, **kwargs):
        future = Future()
        future.set_exception(BrokenProcessPool("killed"))
        return future

    def shutdown(self, *args, **kwargs):
        pass
