"""Suite-wide hygiene: worker processes (collectors, demo recorders) that a failed or timed-out
test leaves behind must not keep the pytest process from exiting."""
import multiprocessing as mp


def pytest_sessionfinish(session, exitstatus):
    children = mp.active_children()
    for p in children:
        p.terminate()
    for p in children:
        p.join(timeout=5)
        if p.is_alive():
            p.kill()
