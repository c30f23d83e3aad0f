"""A small VM with systemd as PID 1, to run the daemon's units for real (CI has no systemd).

tests/systemd/test_systemd_vm.py boots it twice and checks, each as its own case, what the guest
saw: READY and STATUS=, estimates on candump that match the plant, the watchdog, kill -9, a bad
key, the stop, the sandbox and the real-time drop-in, and a boot with vcan0 from the networkd
files alone (docs/deploy.md). Its first full run found a defect the offline tests had missed:
the plant's looped stop restarts from standstill at 30 m/s, and the fused speed then came out
1.6-3 m/s high while VALID (fixed: docs/observer.md, D18; 0.10 m/s RMSE in the guest since).

What it took (each measured here): 2G of guest memory (with 1G and vng's initramfs the emulated
boot stops before the kernel's first line), software emulation even where /dev/kvm exists (the
guest hung on this machine's), /var/lib/private unmounted in the guest (virtme-ng's init puts a
1777 tmpfs there, and systemd then fails every DynamicUser= unit with a StateDirectory= with
status 238/STATE_DIRECTORY), a machine-id in the root and journald restarted in the guest (else
it keeps no journal), and a drop-in giving the estimator 180 s to start (the unit's 30 s was once
too short at the second boot, beside the plant's own start).

The root is a Debian bookworm ``minbase`` built by mmdebstrap (systemd, udev, iproute2,
can-utils, python3), with the project installed as docs/deploy.md tells a user to (a venv in
/opt/tireobs, the entry points linked into /usr/local/bin) and the CAN modules of the vcan VM's
Debian kernel. It is packed into an ext4 image and booted with virtme-ng from a virtio disk
(``--root-disk``: imports from a block device, not over 9p), systemd as init, under software
emulation; the guest script's results come back through a 9p directory. Cache:
``$TIREOBS_VM_CACHE/systemd`` (or ``~/.cache/tireobs-can/vm/systemd``): the root, about 400 MB,
rebuilt when its package lists change; the project is reinstalled into it on every run. By hand:

    python tests/systemd/systemd_vm.py      # builds, boots twice, prints what the guest saw
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import subprocess
import sys
import uuid
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "vcan"))
import guest
import vcan_vm

REPO = vcan_vm.REPO
CACHE = vcan_vm.CACHE / "systemd"
SUITE = "bookworm"
ROOT_PACKAGES = ["systemd", "systemd-sysv", "udev", "dbus", "iproute2", "can-utils", "kmod",
                 "procps", "util-linux", "python3", "python3-venv"]
HOST_PACKAGES = ["mmdebstrap", "e2fsprogs"]
VENV_PACKAGES = vcan_vm.VENV_PACKAGES[:-1]  # numpy, python-can, cantools, pyyaml: no pytest
CAN_MODULES = ["kernel/net/can", "kernel/drivers/net/can/vcan.ko"]
GUEST_OUT = "/opt/tireobs-out"  # in the guest; a 9p directory of the host's
GUEST_SRC = "/opt/tireobs-src"  # the checkout's systemd/ and the guest script, copied in


def _run(cmd: list[str], **kw: object) -> subprocess.CompletedProcess:
    return vcan_vm._run(cmd, **kw)


def _install_host_packages() -> None:
    vcan_vm._install_packages()
    if not shutil.which("mmdebstrap") or not shutil.which("mke2fs"):
        _run(vcan_vm._root_cmd(["apt-get", "install", "-y", "-qq", "--no-install-recommends",
                                *HOST_PACKAGES]))


def _wheels(dest: Path) -> None:
    """The dependencies' wheels and the project's own, built here (the guest has no PyPI)."""
    dest.mkdir(parents=True, exist_ok=True)
    _run([sys.executable, "-m", "pip", "download", "-q", "-d", str(dest), "--only-binary=:all:",
          *VENV_PACKAGES])
    for old in dest.glob("tireobs_can-*.whl"):
        old.unlink()
    _run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "-w", str(dest), str(REPO)])


def _base_root(version: str, modroot: Path) -> Path:
    """The cached root: Debian packages, the dependencies' venv and the CAN modules."""
    key = hashlib.sha256(" ".join([SUITE, version, *ROOT_PACKAGES, *VENV_PACKAGES]).encode()
                         ).hexdigest()[:12]
    root = CACHE / f"root-{key}"
    if (root / ".complete").exists():
        return root
    for old in CACHE.glob("root-*"):
        shutil.rmtree(old, ignore_errors=True)
    CACHE.mkdir(parents=True, exist_ok=True)
    tmp = CACHE / "root.tmp"
    shutil.rmtree(tmp, ignore_errors=True)
    _run(["mmdebstrap", "--quiet", "--variant=minbase", f"--include={','.join(ROOT_PACKAGES)}",
          SUITE, str(tmp)], timeout=1800)
    mods = tmp / "lib" / "modules" / version
    for rel in CAN_MODULES:
        (mods / rel).parent.mkdir(parents=True, exist_ok=True)
        src = modroot / "lib" / "modules" / version / rel
        (shutil.copytree if src.is_dir() else shutil.copy2)(src, mods / rel)
    for name in ("modules.order", "modules.builtin", "modules.builtin.modinfo"):
        shutil.copy2(modroot / "lib" / "modules" / version / name, mods / name)
    _run(["depmod", "-b", str(tmp), version])
    # The guest's console is ttyS0 only: no getty to wait for, nothing to log in to.
    (tmp / "etc" / "hostname").write_text("tireobs-vm\n")
    _run(["chroot", str(tmp), "/usr/bin/python3", "-m", "venv", "/opt/tireobs"])
    tmp.rename(root)
    (root / ".complete").write_text(key)
    return root


def _install_project(root: Path) -> None:
    """docs/deploy.md's install, run in the root: the venv, pip install, the entry points."""
    wheels = root / "tmp" / "wheels"
    shutil.rmtree(wheels, ignore_errors=True)
    _wheels(wheels)
    env = ["/usr/bin/env", "-i", "PATH=/usr/sbin:/usr/bin:/sbin:/bin", "HOME=/root"]
    _run(["chroot", str(root), *env, "/opt/tireobs/bin/pip", "install", "-q", "--no-index",
          "--find-links", "/tmp/wheels", "--force-reinstall", "tireobs-can"], timeout=600)
    for exe in ("tireobs-can", "tireobs-plant"):
        link = root / "usr" / "local" / "bin" / exe
        link.unlink(missing_ok=True)
        link.symlink_to(f"/opt/tireobs/bin/{exe}")
    shutil.rmtree(wheels, ignore_errors=True)
    # minbase leaves /etc/machine-id empty: journald then keeps no journal at all (and the
    # tests read the units' lines from it); a vehicle computer has one from its install.
    machine_id = root / "etc" / "machine-id"
    if not machine_id.read_text().strip():
        machine_id.write_text(uuid.uuid4().hex + "\n")
    src = root / GUEST_SRC.lstrip("/")
    shutil.rmtree(src, ignore_errors=True)
    shutil.copytree(REPO / "systemd", src / "systemd")
    shutil.copy2(Path(__file__).with_name("guest.py"), src / "guest.py")
    (root / GUEST_OUT.lstrip("/")).mkdir(parents=True, exist_ok=True)  # the 9p mount point
    _plant_lap(root / guest.LAPS.lstrip("/"))


def _plant_lap(directory: Path) -> None:
    """The bench plant's lap, computed here instead of at each boot; the guest only reads it."""
    shutil.rmtree(directory, ignore_errors=True)
    vcan_vm.plant_laps(directory, (guest.PLANT_SCENARIO,), guest.PLANT_PERIOD_MS / 1e3)
    directory.chmod(0o755)  # read by the unit's dynamic user
    for f in directory.iterdir():
        f.chmod(0o644)


def _image(root: Path) -> Path:
    """A fresh ext4 image of the root for the two boots (the guest writes to it)."""
    img = CACHE / "boot.img"
    size = sum(f.lstat().st_size for f in root.rglob("*") if not f.is_symlink())
    img.unlink(missing_ok=True)
    _run(["mke2fs", "-q", "-t", "ext4", "-d", str(root), str(img),
          f"{int(size * 1.4 / 1e6) + 256}M"], timeout=600)
    return img


def boot_twice(timeout: float = 2400.0, stall: float = 480.0) -> dict[str, dict]:
    """Build the image and boot it twice, running ``guest.py units`` then ``guest.py
    networkd`` (the first boot installs the networkd files for the second); the results of
    each, with the paths of the files the guest left (candump logs) and its steps' times.
    A boot may take ``timeout`` s in all, a step of the guest ``stall`` s from when it began
    (its trace file grows at each): a slow host makes a slower pass, not an error."""
    _install_host_packages()
    vmlinuz, modroot = vcan_vm._kernel()
    version = vmlinuz.name.removeprefix("vmlinuz-")
    bindir = vcan_vm._virtme()
    root = _base_root(version, modroot)
    _install_project(root)
    img = _image(root)
    env = {**os.environ, "PATH": f"{bindir}:{os.environ.get('PATH', '')}"}
    out: dict[str, dict] = {}
    try:
        for stage in ("units", "networkd"):
            shared = CACHE / f"out-{stage}"
            shutil.rmtree(shared, ignore_errors=True)
            shared.mkdir(parents=True)
            cmd = [str(bindir / "vng"), "--run", str(vmlinuz), "--root-disk", str(img),
                   "--root-fstype", "ext4", "--rw", "--systemd", "--force-9p",
                   # Emulated, as the vcan VM: this machine has a /dev/kvm on which the guest
                   # stops before the kernel's first line. 1G with vng's initramfs did too;
                   # 2G boots in about 25 s.
                   "--disable-kvm", "--memory", "2G", "--cpus", "2",
                   "--verbose",
                   "--rwdir", f"{GUEST_OUT}={shared}",
                   "--exec", f"/usr/bin/python3 {GUEST_SRC}/guest.py {stage}"]
            res = vcan_vm.run_vm(cmd, timeout, env, progress=shared / "trace", stall=stall)
            results_file = shared / "results.json"
            if not results_file.exists():
                steps = (shared / "trace").read_text() if (shared / "trace").exists() else ""
                raise RuntimeError(f"the {stage} boot left no results (exit {res.returncode}); "
                                   f"its steps:\n{steps}\n{res.output[-4000:]}")
            results = json.loads(results_file.read_text())
            results["steps"] = (shared / "trace").read_text().splitlines()
            results["files"] = {f.name: str(f) for f in shared.iterdir()}
            results["vm_output"] = res.output[-4000:]
            out[stage] = results
    finally:
        img.unlink(missing_ok=True)
    return out


if __name__ == "__main__":
    print(json.dumps(boot_twice(), indent=1))
