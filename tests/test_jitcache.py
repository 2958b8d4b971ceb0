"""numba's cache saved by two processes at once (tsph_core.jitcache).

Two processes compile two signatures of one cached function at the same
moment on an empty cache.  Without the lock both read the empty index and
both claim the first data file name, so one signature is lost from the
index, and the surviving entry may name the other signature's machine
code (what crashed a CI worker).  With it, both signatures are in the
index, each with its own data file, and a third process loads both from
the cache and computes with them correctly."""
import os
import pickle
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("fcntl")

ROOT = Path(__file__).resolve().parents[1]

KERNEL = '''
import numba

@numba.njit(cache=True)
def half(x):
    return x / 2 + 1
'''

#: one compiling process, the lock installed or not (argv[2]).  Between
#: reading the index and writing it back, each waits for the other to get
#: there: without the lock both arrive, and both have read the empty index;
#: with it the second waits for the lock, and the first goes on alone
#: after 0.3 s
WORKER = '''
import sys, time
from pathlib import Path
locked = sys.argv[2] == "locked"
if locked:
    from tsph_core import jitcache
    assert jitcache.install()
from numba.core import caching
save_index = caching.IndexDataCacheFile._save_index
here = Path(sys.argv[3])
def meet_then_save(self, overloads):
    (here / f"saving-{sys.argv[1]}").touch()
    give_up = time.monotonic() + (0.3 if locked else 60.0)
    while len(list(here.glob("saving-*"))) < 2 and time.monotonic() < give_up:
        time.sleep(0.01)
    save_index(self, overloads)
caching.IndexDataCacheFile._save_index = meet_then_save
from kernel import half
half({"int": 3, "float": 3.5}[sys.argv[1]])
'''

#: a fresh process, the lock installed: both signatures from the cache
LOADER = '''
from tsph_core import jitcache
from kernel import half
assert half(3) == 2.5 and half(3.5) == 2.75, (half(3), half(3.5))
print(len(half.stats.cache_hits), sum(half.stats.cache_misses.values()))
'''


def _index(cache: Path) -> dict:
    (index,) = cache.rglob("kernel.half-*.nbi")
    with open(index, "rb") as f:
        pickle.load(f)  # numba's version
        _stamp, overloads = pickle.loads(f.read())
    return overloads


def _compile_at_once(folder: Path, mode: str) -> dict:
    folder.mkdir()
    (folder / "kernel.py").write_text(KERNEL)
    (folder / "worker.py").write_text(WORKER)
    env = {**os.environ, "NUMBA_CACHE_DIR": str(folder / "cache"),
           "PYTHONPATH": os.pathsep.join([str(folder), str(ROOT)])}
    procs = [subprocess.Popen([sys.executable, "worker.py", kind, mode, str(folder)], cwd=folder,
                              env=env, stderr=subprocess.PIPE, text=True)
             for kind in ("int", "float")]
    for p in procs:
        _, err = p.communicate(timeout=120)
        assert p.returncode == 0, err
    return env


def test_two_processes_saving_two_signatures_at_once_keep_both(tmp_path):
    # the control: without the lock the race happens in this set-up
    _compile_at_once(tmp_path / "bare", "bare")
    assert len(_index(tmp_path / "bare" / "cache")) == 1
    # with it, both signatures and two data files
    env = _compile_at_once(tmp_path / "locked", "locked")
    overloads = _index(tmp_path / "locked" / "cache")
    assert len(overloads) == 2 and len(set(overloads.values())) == 2
    out = subprocess.run([sys.executable, "-c", LOADER], cwd=tmp_path / "locked", env=env,
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["2", "0"], out.stdout  # two loaded, none compiled


def test_removing_a_cached_function_waits_for_a_load_in_progress(tmp_path):
    """tsph_core.fused._drop_stale_cache deletes stale compiled code with
    jitcache.remove: while another holder has the index's shared lock (a
    load reading the index and its data), nothing is deleted; once it lets
    go, the index and its data files go, and other functions' files stay."""
    import fcntl
    import threading
    import time

    from tsph_core import jitcache

    index = tmp_path / "fused.half-3.py311.nbi"
    data = [tmp_path / "fused.half-3.py311.1.nbc", tmp_path / "fused.half-3.py311.2.nbc"]
    other = tmp_path / "fused.halve-9.py311.1.nbc"
    for f in [index, *data, other]:
        f.write_bytes(b"x")
    with jitcache._locked(str(index), fcntl.LOCK_SH):
        remover = threading.Thread(target=jitcache.remove, args=(index,))
        remover.start()
        time.sleep(0.3)
        assert remover.is_alive() and index.exists() and all(f.exists() for f in data)
    remover.join(5)
    assert not remover.is_alive()
    assert not index.exists() and not any(f.exists() for f in data) and other.exists()
