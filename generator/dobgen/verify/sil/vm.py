"""A small VM that provides a SocketCAN ``vcan0`` where the host kernel has no CAN.

qemu-system-x86_64 (TCG) boots Debian's own kernel with a busybox initramfs that
loads virtio, 9p and the CAN modules, mounts the host root read-only over
virtio-9p and a writable results directory, chroots into the host root, creates
``vcan0`` and runs one command there.  Its exit code comes back through a file.
The guest's init script is ``sil/guest_init.sh``; the kernel and its modules are
fetched by ``dobgen setup`` into the per-user cache (:func:`dobgen.app.resources.guest_dir`).
"""

from __future__ import annotations

import gzip
import io
import os
import shlex
import shutil
import subprocess
import tempfile
import time
from pathlib import Path

from dobgen.app.resources import guest_dir, sil_dir
from dobgen.errors import VerificationError

__all__ = ["available", "run_in_vm", "last_line", "STALL_S"]

MODULES = ["virtio_pci", "9pnet_virtio", "9p", "can_raw", "vcan"]
BUSYBOX = Path("/bin/busybox")


def available() -> tuple[bool, str]:
    if shutil.which("qemu-system-x86_64") is None:
        return False, "qemu-system-x86_64 not installed (scripts/setup.sh installs it)"
    if not (guest_dir() / "vmlinuz").exists():
        return False, f"guest kernel missing in {guest_dir()} (`dobgen setup` fetches it)"
    if not BUSYBOX.exists():
        return False, "busybox-static not installed (scripts/setup.sh installs it)"
    return True, ""


def _module_order(kver: str) -> list[Path]:
    order: list[Path] = []
    for m in MODULES:
        r = subprocess.run(
            ["modprobe", "-d", str(guest_dir() / "modroot"), "-S", kver, "--show-depends", m],
            capture_output=True,
            text=True,
        )
        if r.returncode != 0:
            raise VerificationError(f"guest module {m} not resolvable: {r.stderr.strip()}")
        for line in r.stdout.splitlines():
            parts = line.split()
            if parts and parts[0] == "insmod":
                p = Path(parts[1])
                if p not in order:
                    order.append(p)
    return order


def _initramfs(
    dest: Path,
    results: Path,
    cwd: Path,
    cmd: list[str],
    env: dict[str, str],
    channels: tuple[str, ...] = ("vcan0",),
) -> None:
    kver = (guest_dir() / "kver").read_text().strip()
    mods = _module_order(kver)
    setup = " && ".join(
        f"ip link add {shlex.quote(c)} type vcan && ip link set up {shlex.quote(c)}"
        for c in channels
    )
    env = dict(env)
    env.setdefault("TMPDIR", str(results / "tmp"))  # the host's /tmp stays visible (read-only)
    (results / "tmp").mkdir(exist_ok=True)
    envs = " ".join(f"{k}={shlex.quote(v)}" for k, v in sorted(env.items()))
    init = (sil_dir() / "guest_init.sh").read_text().replace("@RESULTS@", str(results))
    hello = shlex.quote(f"booted; {' '.join(channels)} up; starting the command")
    (results / "vm.sh").write_text(
        f"set -e\n{setup}\ncd {shlex.quote(str(cwd))}\nset +e\n"
        f'echo "[guest $(cut -d" " -f1 /proc/uptime) s]" {hello}\n'
        f"env {envs} " + " ".join(shlex.quote(c) for c in cmd) + "\n"
    )
    buf = io.BytesIO()
    # newc cpio written with the cpio tool from a staging tree
    stage = Path(tempfile.mkdtemp(prefix="dobgen-initrd-"))
    try:
        (stage / "bin").mkdir()
        shutil.copy2(BUSYBOX, stage / "bin" / "busybox")
        for app in ("sh",):
            os.symlink("busybox", stage / "bin" / app)
        (stage / "mod").mkdir()
        names = []
        for p in mods:
            shutil.copy2(p, stage / "mod" / p.name)
            names.append(p.name)
        (stage / "modules.order").write_text("\n".join(names) + "\n")
        (stage / "init").write_text(init)
        (stage / "init").chmod(0o755)
        files = subprocess.run(
            ["find", "."], cwd=stage, capture_output=True, text=True, check=True
        ).stdout
        r = subprocess.run(
            ["cpio", "-o", "-H", "newc", "--quiet"],
            cwd=stage,
            input=files.encode(),
            capture_output=True,
            check=True,
        )
        buf.write(r.stdout)
    finally:
        shutil.rmtree(stage, ignore_errors=True)
    dest.write_bytes(gzip.compress(buf.getvalue(), 1))


STALL_S = 900.0  # no new guest output (console or log) for this long: the VM is stuck


def _tail(path: Path, n: int = 3000) -> str:
    try:
        return path.read_text(errors="replace")[-n:]
    except OSError:
        return ""


def last_line(text: str) -> str:
    """The last non-blank line of ``text`` ("" if none)."""
    lines = [x for x in text.splitlines() if x.strip()]
    return lines[-1] if lines else ""


def _watch(proc: subprocess.Popen, watched: list[Path], timeout_s: float) -> str | None:
    """Wait for qemu; None when it ended, else why it was stopped (overall limit, or no guest
    output for STALL_S: a stuck guest is told from a slow one by its output, not by a clock)."""
    t0 = last = time.monotonic()
    sizes = None
    while True:
        try:
            proc.wait(timeout=2.0)
            return None
        except subprocess.TimeoutExpired:
            pass
        now = time.monotonic()
        cur = [p.stat().st_size if p.exists() else -1 for p in watched]
        if cur != sizes:
            sizes, last = cur, now
        if now - t0 > timeout_s:
            return f"the SIL VM did not finish within {timeout_s:.0f} s"
        if now - last > STALL_S:
            return f"the SIL VM printed nothing for {STALL_S:.0f} s (stuck)"


def run_in_vm(
    cmd: list[str],
    results: Path,
    cwd: Path,
    timeout_s: float,
    env: dict[str, str] | None = None,
    memory_mb: int = 2048,
    channels: tuple[str, ...] = ("vcan0",),
) -> tuple[int, str]:
    """Boot, run ``cmd`` in the host root (chroot) with the vcan ``channels``; (exit code, output).

    The guest's console (kernel and init lines) is kept as ``results/vm_console.log``, the
    command's output as ``results/vm.log``.  ``timeout_s`` bounds the whole run; a guest that
    prints nothing for :data:`STALL_S` is stopped earlier.
    """
    ok, why = available()
    if not ok:
        raise VerificationError(f"the SIL VM cannot start: {why}")
    results = results.resolve()
    results.mkdir(parents=True, exist_ok=True)
    for f in ("vm.rc", "vm.log", "vm_console.log"):
        (results / f).unlink(missing_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix="dobgen-vm-"))
    console = results / "vm_console.log"
    try:
        initrd = tmp / "initrd.gz"
        _initramfs(initrd, results, cwd, cmd, env or {}, channels)
        qemu = [
            "qemu-system-x86_64",
            "-machine",
            "accel=tcg",
            "-cpu",
            "max",
            "-smp",
            "1",
            "-m",
            str(memory_mb),
            "-kernel",
            str(guest_dir() / "vmlinuz"),
            "-initrd",
            str(initrd),
            "-append",
            "console=ttyS0 quiet panic=-1",
            "-nographic",
            "-no-reboot",
            "-nodefaults",
            "-serial",
            f"file:{console}",
            "-virtfs",
            "local,path=/,mount_tag=hostroot,security_model=none,readonly=on,multidevs=remap",
            "-virtfs",
            f"local,path={results},mount_tag=results,security_model=none",
        ]
        proc = subprocess.Popen(
            qemu, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
        )
        try:
            stopped = _watch(proc, [console, results / "vm.log"], timeout_s)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
        log = _tail(results / "vm.log", 10**6)
        if stopped:
            raise VerificationError(
                f"{stopped}; last guest line: {last_line(log) or '(none)'}; console "
                f"tail:\n{_tail(console)}"
            )
        if not (results / "vm.rc").exists():
            raise VerificationError(
                "the SIL VM ended without an exit code; last guest line: "
                f"{last_line(log) or '(none)'}; console tail:\n{_tail(console)}"
            )
        rc = int((results / "vm.rc").read_text().strip() or "1")
        if rc != 0 and os.environ.get("DOBGEN_VM_DEBUG"):
            log += "\n--- console ---\n" + _tail(console, 4000)
        return rc, log
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
