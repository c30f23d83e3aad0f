"""vcan0 natively, or inside a small QEMU VM where this kernel has no CAN (WSL2, some CI kernels).

The VM boots a Debian kernel that has the CAN modules (fetched once with apt, unpacked into the
cache) with virtme-ng, on this machine's own filesystem over 9p, loads can, can-raw and vcan,
creates vcan0 and runs pytest there. Python trees are slow to import over 9p (about 2.5 ms a
stat), so the test venv and the interpreter's standard library are packed into an ext4 image,
attached as a disk and mounted over their own paths; it is rebuilt when the venv changes. The
checkout itself is copied into the guest's tmpfs at boot and mounted over its path (a few
seconds, then about 5 s less for each process the tests start).
Cache: ``$TIREOBS_VM_CACHE`` or ``~/.cache/tireobs-can/vm`` (about 70 MB kernel, 300 MB venv and
image). By hand:

    python tests/vcan/vcan_vm.py [pytest arguments]      # default: tests/vcan/test_vcan.py
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import shutil
import socket
import subprocess
import sys
import sysconfig
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
CACHE = Path(os.environ.get("TIREOBS_VM_CACHE", Path.home() / ".cache" / "tireobs-can" / "vm"))
APT_PACKAGES = ["qemu-system-x86", "can-utils", "kmod", "busybox-static", "file", "iproute2",
                "e2fsprogs"]
NEEDED_TOOLS = ["qemu-system-x86_64", "candump", "modprobe", "depmod", "busybox", "file", "ip",
                "mke2fs"]
# opendbc: the vehicle profiles' DBCs and checksums (the vcan runs in a car's format)
VENV_PACKAGES = ["numpy", "python-can", "cantools", "pyyaml",
                 *(["opendbc"] if sys.version_info >= (3, 11) else []), "pytest"]
VIRTME = "virtme-ng==1.42"


def native_can() -> bool:
    """Whether this kernel speaks CAN (an AF_CAN raw socket can be opened)."""
    try:
        socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW).close()
    except (OSError, AttributeError):
        return False
    return True


def native_vcan(channel: str = "vcan0") -> tuple[bool, str]:
    """(usable, why not): this kernel has CAN and ``channel`` is, or could be made, a vcan."""
    if not native_can():
        return False, "this kernel has no CAN (AF_CAN unsupported)"
    err = ensure_vcan(channel)
    return (err is None), (err or "")


def _root_cmd(cmd: list[str]) -> list[str]:
    return cmd if os.geteuid() == 0 else ["sudo", "-n", *cmd]


def ensure_vcan(channel: str = "vcan0", txqueuelen: int = 1000) -> str | None:
    """Make ``channel`` an up vcan interface; None when ready, else why it could not be."""
    sys_dir = Path("/sys/class/net") / channel
    steps = []
    if not sys_dir.exists():
        subprocess.run(_root_cmd(["modprobe", "vcan"]), capture_output=True)
        steps.append(["ip", "link", "add", "dev", channel, "type", "vcan"])
    steps.append(["ip", "link", "set", channel, "txqueuelen", str(txqueuelen), "up"])
    for cmd in steps:
        r = subprocess.run(_root_cmd(cmd), capture_output=True, text=True)
        if r.returncode:
            return (f"cannot set up {channel} ({' '.join(cmd)}: {r.stderr.strip()}); create it "
                    f"as root: ip link add dev {channel} type vcan && ip link set {channel} up")
    return None


def _run(cmd: list[str], **kw) -> subprocess.CompletedProcess:
    r = subprocess.run(cmd, capture_output=True, text=True, **kw)
    if r.returncode:
        raise RuntimeError(f"{' '.join(cmd)} failed: {(r.stderr or r.stdout).strip()[-800:]}")
    return r


def _install_packages() -> None:
    if all(shutil.which(t) for t in NEEDED_TOOLS):
        return
    _run(_root_cmd(["apt-get", "update", "-qq"]))
    _run(_root_cmd(["apt-get", "install", "-y", "-qq", "--no-install-recommends",
                    *APT_PACKAGES]))


def _kernel() -> tuple[Path, Path]:
    """(vmlinuz, module root) of a Debian kernel with CAN, unpacked into the cache."""
    try:
        dep = _run(["apt-cache", "depends", "linux-image-amd64"]).stdout
    except RuntimeError:  # no package lists yet
        _run(_root_cmd(["apt-get", "update", "-qq"]))
        dep = _run(["apt-cache", "depends", "linux-image-amd64"]).stdout
    name = next(line.split(":", 1)[1].strip() for line in dep.splitlines()
                if "Depends:" in line and "linux-image-" in line)
    root = CACHE / name
    version = name.removeprefix("linux-image-")
    vmlinuz = root / "boot" / f"vmlinuz-{version}"
    if not (root / "lib" / "modules" / version / "modules.dep").exists():
        CACHE.mkdir(parents=True, exist_ok=True)
        for old in CACHE.glob("*.deb"):
            old.unlink()
        _run(["apt-get", "download", name], cwd=CACHE)
        deb = next(CACHE.glob(f"{name}_*.deb"))
        _run(["dpkg", "-x", str(deb), str(root)])
        _run(["depmod", "-b", str(root), version])
        deb.unlink()
    return vmlinuz, root


def _virtme() -> Path:
    venv = CACHE / "virtme-venv"
    if not (venv / "bin" / "virtme-run").exists():
        _run([sys.executable, "-m", "venv", str(venv)])
        _run([str(venv / "bin" / "pip"), "install", "-q", VIRTME])
    return venv / "bin"


def _test_venv() -> Path:
    """A venv with this checkout (editable) and the test's packages, keyed on what defines it:
    the interpreter, the checkout's path, its dependencies and its build (the C kernel)."""
    key = hashlib.sha256((sys.version + str(REPO) + (REPO / "pyproject.toml").read_text()
                          + (REPO / "setup.py").read_text()
                          + " ".join(VENV_PACKAGES)).encode()).hexdigest()[:12]
    venv = CACHE / f"py-{key}"
    if not (venv / ".complete").exists():
        for old in CACHE.glob("py-*"):  # venvs and images of other keys: about 300 MB each
            if old.is_dir():
                shutil.rmtree(old, ignore_errors=True)
            else:
                old.unlink()
        _run([sys.executable, "-m", "venv", str(venv)])
        pip = str(venv / "bin" / "pip")
        _run([pip, "install", "-q", *VENV_PACKAGES])
        _run([pip, "install", "-q", "--no-deps", "-e", str(REPO)])
        _run([str(venv / "bin" / "python"), "-m", "compileall", "-q", str(venv)])
        (venv / ".complete").write_text(key)
    return venv


def _link_or_copy(src: str, dst: str) -> None:
    try:
        os.link(src, dst)  # the stage is only read by mke2fs: hard links spare the copy
    except OSError:
        shutil.copy2(src, dst)


def _image(venv: Path) -> Path:
    """ext4 image holding the interpreter's prefix (without its site-packages) and the venv."""
    img = venv.with_suffix(".img")
    if img.exists():
        return img
    prefix = Path(sys.base_prefix)
    stage = CACHE / "stage"
    shutil.rmtree(stage, ignore_errors=True)
    stage.mkdir(parents=True)
    site = Path(sysconfig.get_paths(vars={"base": str(prefix)})["purelib"])
    skip = {site, prefix / "lib" / f"python{sys.version_info.major}.{sys.version_info.minor}"
            / "test"}

    def ignore(d: str, names: list[str]) -> list[str]:
        return [n for n in names if Path(d, n) in skip]

    shutil.copytree(prefix, stage / "prefix", symlinks=True, ignore=ignore,
                    copy_function=_link_or_copy)
    shutil.copytree(venv, stage / "venv", symlinks=True, copy_function=_link_or_copy)
    size = sum(f.stat().st_size for f in stage.rglob("*") if f.is_file() and not f.is_symlink())
    tmp = img.with_suffix(".img.tmp")
    _run(["mke2fs", "-q", "-t", "ext4", "-O", "^has_journal", "-d", str(stage), str(tmp),
          f"{int(size * 1.3 / 1e6) + 64}M"])
    tmp.rename(img)
    shutil.rmtree(stage, ignore_errors=True)
    return img


GUEST = r"""
mkdir -p /dev/virtio-ports
for p in /sys/class/virtio-ports/*; do
    n=$(cat "$p/name" 2>/dev/null); [ -n "$n" ] && ln -sf "/dev/${p##*/}" "/dev/virtio-ports/$n"
done
exec >/dev/virtio-ports/virtme.stdout 2>/dev/virtio-ports/virtme.stderr
trace() { echo "$(cut -d' ' -f1 /proc/uptime) $*" >> "@OUT@/trace"; }
trace booted
set -e
modprobe -d "@MODROOT@" -a virtio_blk ext4 can can-raw vcan
for _ in 1 2 3 4 5 6 7 8 9 10; do [ -e /sys/block/vda ] && break; sleep 0.2; done
for d in /sys/block/vd*; do
    case "$(cat "$d/serial" 2>/dev/null)" in *tireobspy) disk=/dev/${d##*/} ;; esac
done
mkdir -p /run/pyimg && mount -t ext4 -o ro "$disk" /run/pyimg
mount --bind /run/pyimg/prefix "@PREFIX@" && mount --bind /run/pyimg/venv "@VENV@"
ip link add dev vcan0 type vcan && ip link set vcan0 txqueuelen 1000 up
# The checkout's own modules over 9p cost each new Python process about 5 s: a tmpfs copy
mkdir -p /dev/shm/repo
tar -C "@REPO@" --exclude=./.git --exclude=./build --exclude="./.*_cache" \
    --exclude=./.hypothesis -cf - . | tar -C /dev/shm/repo -xf -
mount --bind /dev/shm/repo "@REPO@"
# the plant's laps the host computed (run_tests' laps), where the guest keeps its own too
mkdir -p /dev/shm/laps && { cp "@LAPS@"/*.npy /dev/shm/laps/ 2>/dev/null || true; }
trace "disk $disk mounted, vcan0 up, checkout in tmpfs; pytest"
export HOME="@OUT@" TMPDIR="@OUT@" TIREOBS_IN_VM=1 PATH="@VENV@/bin:$PATH" PYTHONUNBUFFERED=1
export TIREOBS_VCAN_LAPS=/dev/shm/laps
cd "@REPO@"
set +e
timeout @TIMEOUT@ "@VENV@/bin/python" -m pytest -p no:cacheprovider -q -rs -s \
    --basetemp=/dev/shm/pytest @ARGS@ > "@OUT@/pytest.log" 2>&1
rc=$?
trace "pytest exit $rc"
cat "@OUT@/pytest.log"
exit $rc
"""


def plant_laps(directory: Path, scenarios: tuple[str, ...], sample_period: float,
               vehicles: tuple[str, ...] = ()) -> None:
    """A guest plant's laps, computed here about 12 times faster than its emulated CPU would
    (a lap that does not match there, another numpy say, is computed there); ``vehicles``:
    each scenario on each of those cars instead (firmware_sim.car)."""
    from firmware_sim.car import car_scenario
    from firmware_sim.lap_cache import precomputed_lap
    from firmware_sim.scenario import load_scenario
    from tireobs_can.config import load_profile

    for name in scenarios:
        sc = load_scenario(name).resampled(sample_period)
        for car in vehicles or (None,):
            precomputed_lap(sc if car is None else car_scenario(sc, load_profile(car)),
                            directory)


@dataclass
class VmResult:
    returncode: int
    output: str


def run_tests(pytest_args: list[str], timeout: float = 3600.0, cpus: int = 2,
              laps: Callable[[Path], None] | None = None, stall: float = 900.0) -> VmResult:
    """Run pytest inside the VM; its exit status and output come back. ``laps``: fills a
    directory with plant laps for the guest (``TIREOBS_VCAN_LAPS`` there), computed here.
    ``timeout`` bounds the whole run; ``stall`` the time without a word from the guest's
    pytest (its output grows with each test: a slow host is a slower pass, not an error)."""
    _install_packages()
    vmlinuz, modroot = _kernel()
    bindir = _virtme()
    venv = _test_venv()
    img = _image(venv)
    out = CACHE / "run"
    shutil.rmtree(out, ignore_errors=True)
    out.mkdir(parents=True)
    (out / "laps").mkdir()
    if laps is not None:
        laps(out / "laps")
    guest_timeout = int(timeout - 60)
    script = GUEST
    for k, v in {"@PREFIX@": sys.base_prefix, "@VENV@": str(venv), "@MODROOT@": str(modroot),
                 "@OUT@": str(out), "@REPO@": str(REPO), "@LAPS@": str(out / "laps"),
                 "@TIMEOUT@": str(guest_timeout),
                 "@ARGS@": " ".join(f"'{a}'" for a in pytest_args)}.items():
        script = script.replace(k, v)
    (out / "guest.sh").write_text(script)
    cmd = [str(bindir / "virtme-run"), "--kimg", str(vmlinuz), "--mods", "auto",
           "--disable-kvm", "--force-9p", "--memory", "1G", "--cpus", str(cpus),
           "--rwdir", str(out), "--blk-disk", f"tireobspy={img}", "--show-boot-console",
           "--script-sh", f"sh {out / 'guest.sh'}"]
    env = {**os.environ, "PATH": f"{bindir}:{os.environ.get('PATH', '')}"}
    res = run_vm(cmd, timeout, env, progress=out / "pytest.log", stall=stall)
    if res.returncode == 124:  # what the guest left before it was stopped
        for name in ("trace", "pytest.log"):
            if (out / name).exists():
                res.output += f"\n--- guest {name}:\n{(out / name).read_text()[-4000:]}"
    return res


def run_vm(cmd: list[str], timeout: float, env: dict[str, str], progress: Path | None = None,
           stall: float | None = None) -> VmResult:
    """Run a VM command in its own session, under normal scheduling. It is stopped after
    ``timeout`` s in all, or sooner when ``progress`` (a file the guest writes as it goes) has
    not grown for ``stall`` s: a slow host makes a slower run, a hung guest an error. Then every
    process below it (qemu too, which holds the output pipes) is killed and what it printed so
    far comes back, exit 124. A caller that runs SCHED_FIFO (a daemon started in-process asks
    for it) would hand that to qemu, whose spinning vCPU threads then starve its own timer
    thread: the guest hangs in early boot."""
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            env=env, stdin=subprocess.DEVNULL, start_new_session=True,
                            preexec_fn=_normal_scheduling)
    start = last = time.monotonic()
    size = -1
    while True:
        try:
            out, _ = proc.communicate(timeout=5.0)  # retried: no output is lost
            return VmResult(proc.returncode, out)
        except subprocess.TimeoutExpired:
            pass
        now = time.monotonic()
        if progress is not None:
            grown = progress.stat().st_size if progress.exists() else 0
            if grown != size:
                size, last = grown, now
        if now - start > timeout:
            why = f"VM timed out after {timeout:.0f} s"
        elif stall is not None and now - last > stall:
            why = f"VM stopped: no progress in {progress} for {stall:.0f} s"
        else:
            continue
        for pid in [*_descendants(proc.pid), proc.pid]:  # qemu holds the output pipe
            with contextlib.suppress(OSError):
                os.kill(pid, 9)
        out, _ = proc.communicate()
        return VmResult(124, f"{why} (after {now - start:.0f} s)\n{out or ''}")


def _normal_scheduling() -> None:
    os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))


def _descendants(pid: int) -> list[int]:
    """Every process below ``pid`` (from /proc: its children, theirs, ...)."""
    children: dict[int, list[int]] = {}
    for stat in Path("/proc").glob("[0-9]*/stat"):
        with contextlib.suppress(OSError, ValueError, IndexError):
            fields = stat.read_text().rsplit(")", 1)[1].split()
            children.setdefault(int(fields[1]), []).append(int(stat.parent.name))
    out, todo = [], [pid]
    while todo:
        for child in children.get(todo.pop(), []):
            out.append(child)
            todo.append(child)
    return out

if __name__ == "__main__":
    args = sys.argv[1:]
    if not any(a.endswith(".py") or "::" in a for a in args):
        args = [str(REPO / "tests" / "vcan" / "test_vcan.py"), *args]
    res = run_tests(args)
    print(res.output)
    sys.exit(res.returncode)
