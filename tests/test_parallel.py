"""``colalib.pipeline.parallel.ray_init`` against a stand-in ``ray`` module: a local instance that times out
during startup is started again; other errors, a cluster address, and the last attempt's timeout are raised."""

import sys
import types

import pytest

from colalib.pipeline import parallel

TIMEOUT = "The current node timed out during startup. This could happen because ..."


class FakeRay(types.ModuleType):
    def __init__(self, failures: list):
        super().__init__("ray")
        self.failures = list(failures)  # what each ray.init call raises (None: starts)
        self.calls, self.shutdowns, self.up = [], 0, False

    def is_initialized(self):
        return self.up

    def init(self, **kwargs):
        self.calls.append(kwargs)
        err = self.failures.pop(0) if self.failures else None
        if err is not None:
            raise err
        self.up = True

    def shutdown(self):
        self.shutdowns += 1
        self.up = False


@pytest.fixture
def fake_ray(monkeypatch):
    def install(failures):
        fake = FakeRay(failures)
        monkeypatch.setitem(sys.modules, "ray", fake)
        return fake
    monkeypatch.delenv("RAY_ADDRESS", raising=False)
    return install


def test_local_start_is_retried_after_a_startup_timeout(fake_ray):
    ray = fake_ray([Exception(TIMEOUT)])
    with pytest.warns(RuntimeWarning, match="attempt 1 of 3"):
        parallel.ray_init(2)
    assert ray.up and len(ray.calls) == 2 and ray.shutdowns == 1
    assert all(c["num_cpus"] == 2 for c in ray.calls)


def test_local_start_gives_up_after_the_last_attempt(fake_ray):
    ray = fake_ray([Exception(TIMEOUT)] * parallel.RAY_LOCAL_START_ATTEMPTS)
    with pytest.warns(RuntimeWarning), pytest.raises(Exception, match="timed out during startup"):
        parallel.ray_init(2)
    assert len(ray.calls) == parallel.RAY_LOCAL_START_ATTEMPTS and not ray.up


def test_other_errors_are_not_retried(fake_ray):
    ray = fake_ray([ValueError("bad num_cpus")])
    with pytest.raises(ValueError, match="bad num_cpus"):
        parallel.ray_init(2)
    assert len(ray.calls) == 1


def test_a_cluster_address_is_tried_once(fake_ray, monkeypatch):
    monkeypatch.setenv("RAY_ADDRESS", "ray://head:10001")
    ray = fake_ray([Exception(TIMEOUT)])
    with pytest.raises(Exception, match="timed out"):
        parallel.ray_init(2)
    assert ray.calls == [dict(address="ray://head:10001", include_dashboard=False, log_to_driver=False,
                              configure_logging=False)]


def test_a_running_instance_is_reused(fake_ray):
    ray = fake_ray([])
    parallel.ray_init(2)
    parallel.ray_init(2)
    assert len(ray.calls) == 1
