"""bench/gpu/kcache.sh on the CPU: a kernel cache packed on one "machine" and unpacked into an empty cache makes the
next process load the module instead of compiling it (CPU objects stand in for the CUDA binaries: KCACHE_KEEP)."""

import os
import subprocess
import sys
import textwrap

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SCRIPT = os.path.join(REPO, "bench", "gpu", "kcache.sh")
KERNEL = textwrap.dedent("""
    import warp as wp
    wp.config.verbose = True

    @wp.kernel
    def kcache_probe(a: wp.array(dtype=float)):
        a[wp.tid()] = 3.0 * float(wp.tid()) + 0.25

    a = wp.zeros(4, dtype=float, device="cpu")
    wp.launch(kcache_probe, dim=4, inputs=[a], device="cpu")
    print("values", a.numpy().tolist())
""")


def _run(args, cache, tmp_path, **extra):
    env = dict(os.environ, WARP_CACHE_PATH=str(cache), PATH=os.path.dirname(sys.executable) + os.pathsep + os.environ["PATH"],
               **extra)
    return subprocess.run(args, env=env, cwd=tmp_path, capture_output=True, text=True, timeout=600)


def test_packed_cache_loads_on_a_fresh_machine(tmp_path):
    probe = tmp_path / "probe.py"
    probe.write_text(KERNEL)
    first = _run([sys.executable, str(probe)], tmp_path / "a", tmp_path)
    assert first.returncode == 0, first.stderr
    assert "Module __main__" in first.stdout and "(compiled)" in first.stdout
    tgz = tmp_path / "warp_kcache.tgz"
    pack = _run(["bash", SCRIPT, "pack", str(tgz)], tmp_path / "a", tmp_path, KCACHE_KEEP="*.o *.meta")
    assert pack.returncode == 0, pack.stderr
    assert "kcache: packed" in pack.stdout and tgz.is_file()
    unpack = _run(["bash", SCRIPT, "unpack", str(tgz)], tmp_path / "b", tmp_path)
    assert unpack.returncode == 0, unpack.stderr
    second = _run([sys.executable, str(probe)], tmp_path / "b", tmp_path)
    assert second.returncode == 0, second.stderr
    lines = [x for x in second.stdout.splitlines() if "Module __main__" in x]
    assert lines and all("(cached)" in x for x in lines), lines  # loaded from the unpacked cache, not compiled
    assert second.stdout.splitlines()[-1] == first.stdout.splitlines()[-1] == "values [0.25, 3.25, 6.25, 9.25]"


def test_bad_use_is_one_line(tmp_path):
    out = _run(["bash", SCRIPT, "unpack", str(tmp_path / "missing.tgz")], tmp_path / "c", tmp_path)
    assert out.returncode == 1 and out.stderr.strip().endswith("missing.tgz: no such file")
    out = _run(["bash", SCRIPT, "pack"], tmp_path / "c", tmp_path)
    assert out.returncode == 2 and "usage" in out.stderr
