"""Suite-wide hygiene and scheduling.

Worker processes (collectors, demo recorders) that a failed or timed-out test leaves behind must
not keep the pytest process from exiting. The suite runs on two pytest workers, a file at a time
(`scripts/test.sh`: `--dist loadfile --no-loadscope-reorder`); the files that take longest are
collected first so that neither worker is left with a long file at the end while the other idles
(from `--durations`: the Ray cluster's file, kill-and-resume, the every-cell training runs,
export, sysid)."""
import multiprocessing as mp
from pathlib import Path

LONGEST_FIRST = ("test_ray.py", "test_train_resume.py", "test_cells.py", "test_export.py", "test_sysid.py",
                 "test_ppo_env.py", "test_demos.py", "test_policy_modules.py", "test_serve.py", "test_envs.py",
                 "test_bad_inputs.py", "test_eval_log.py")


def pytest_collection_modifyitems(session, config, items):
    rank = {name: i for i, name in enumerate(LONGEST_FIRST)}
    items.sort(key=lambda item: rank.get(Path(str(item.fspath)).name, len(rank)))  # stable: in-file order kept


def pytest_sessionfinish(session, exitstatus):
    children = mp.active_children()
    for p in children:
        p.terminate()
    for p in children:
        p.join(timeout=5)
        if p.is_alive():
            p.kill()
