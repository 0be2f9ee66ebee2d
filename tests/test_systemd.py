"""The files in ``systemd/``: the unit passes ``systemd-analyze verify`` and says what
issue #4 requires; the sysusers file creates the users; the networkd files use only keys
the installed ``systemd-networkd`` knows.

``systemd-analyze`` (Debian package ``systemd``) runs on the unit file alone, no systemd
as PID 1 needed.  ``verify --root=DIR`` resolves the unit's dependencies and the
``ExecStart=`` binary inside DIR: the test builds DIR with the host's stock units
(``sysinit.target`` & co.) and a stand-in ``/usr/bin/gripperd``, so a real problem in the
unit (a wrong key, an unparsable value, a missing dependency) fails the test.  verify
reports bad values only as "ignoring" warnings with exit status 0, so any output fails.
"""

from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

import pytest

SYSTEMD_DIR = Path(__file__).resolve().parent.parent / "systemd"
UNIT = SYSTEMD_DIR / "gripperd.service"
EXEC = "/usr/bin/gripperd"
NETWORKD_CANDIDATES = ("/lib/systemd/systemd-networkd", "/usr/lib/systemd/systemd-networkd")
STOCK_UNITS_CANDIDATES = ("/lib/systemd/system", "/usr/lib/systemd/system")

ANALYZE = shutil.which("systemd-analyze")
needs_analyze = pytest.mark.skipif(
    ANALYZE is None,
    reason="systemd-analyze not installed (Debian: apt-get install systemd)",
)


def _settings(path: Path) -> dict[str, list[str]]:
    """``Section.Key -> values`` of a systemd ini file (comments and blank lines skipped)."""
    out: dict[str, list[str]] = {}
    section = ""
    for raw in path.read_text().splitlines():
        line = raw.strip()
        if not line or line.startswith(("#", ";")):
            continue
        if line.startswith("[") and line.endswith("]"):
            section = line[1:-1]
            continue
        key, sep, value = line.partition("=")
        assert sep, f"{path.name}: not a Key=value line: {raw!r}"
        out.setdefault(f"{section}.{key.strip()}", []).append(value.strip())
    return out


def _one(settings: dict[str, list[str]], key: str) -> str:
    values = settings.get(key)
    assert values, f"{key} missing"
    assert len(values) == 1, f"{key} given {len(values)} times"
    return values[0]


def _verify_root(tmp_path: Path) -> Path:
    root = tmp_path / "root"
    stock = next((Path(p) for p in STOCK_UNITS_CANDIDATES if Path(p).is_dir()), None)
    if stock is None:
        pytest.skip("no stock systemd unit directory to resolve dependencies against")
    shutil.copytree(stock, root / "usr/lib/systemd/system", symlinks=True)
    (root / "etc/systemd/system").mkdir(parents=True)
    binary = root / EXEC.lstrip("/")
    binary.parent.mkdir(parents=True, exist_ok=True)
    binary.write_text("#!/bin/sh\nexit 0\n")
    binary.chmod(0o755)
    return root


def _verify(root: Path, unit_text: str) -> subprocess.CompletedProcess[str]:
    assert ANALYZE is not None
    (root / "etc/systemd/system/gripperd.service").write_text(unit_text)
    return subprocess.run(
        [ANALYZE, "verify", "--man=no", f"--root={root}", "gripperd.service"],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )


@pytest.mark.process
@needs_analyze
def test_unit_passes_systemd_analyze_verify(tmp_path: Path) -> None:
    result = _verify(_verify_root(tmp_path), UNIT.read_text())
    assert result.returncode == 0, result.stdout + result.stderr
    assert result.stdout + result.stderr == "", result.stdout + result.stderr


@needs_analyze
@pytest.mark.parametrize(
    ("old", "new"),
    [
        ("WatchdogSec=1s", "WatchdogSec=soon"),
        ("Type=notify", "Tpye=notify"),
        ("AF_UNIX AF_CAN", "AF_UNIX AF_NOPE"),
        (f"ExecStart={EXEC}", f"ExecStart={EXEC}-missing"),
    ],
)
@pytest.mark.process
def test_verify_is_meaningful(tmp_path: Path, old: str, new: str) -> None:
    """The verify set-up catches broken units: the passing verdict above means something."""
    text = UNIT.read_text()
    assert old in text
    result = _verify(_verify_root(tmp_path), text.replace(old, new, 1))
    assert result.returncode != 0 or result.stdout + result.stderr != ""


def test_unit_says_what_the_issue_requires() -> None:
    s = _settings(UNIT)
    assert _one(s, "Service.Type") == "notify"
    assert _one(s, "Service.NotifyAccess") == "main"
    assert _one(s, "Service.WatchdogSec") == "1s"
    assert _one(s, "Service.Restart") == "on-failure"
    assert _one(s, "Service.KillSignal") == "SIGTERM"
    for key in ("RestartSec", "TimeoutStopSec", "TimeoutStartSec"):
        _one(s, f"Service.{key}")
    assert _one(s, "Service.ExecStart").split() == [
        EXEC,
        "run",
        "--config",
        "/etc/gripperd/gripperd.yaml",
    ]
    assert (_one(s, "Service.User"), _one(s, "Service.Group")) == ("gripperd", "gripperd")
    assert _one(s, "Service.RuntimeDirectory") == "gripperd"
    assert _one(s, "Service.ConfigurationDirectory") == "gripperd"
    assert "gripperd-operators" in _one(s, "Service.SupplementaryGroups").split()


def test_the_installed_configuration_fits_the_unit() -> None:
    """config/gripperd.yaml (the /etc template) puts its files where the unit lets it write."""
    from gripperd.schema import load_config  # noqa: PLC0415

    s = _settings(UNIT)
    cfg = load_config(SYSTEMD_DIR.parent / "config" / "gripperd.yaml")
    runtime = Path("/run") / _one(s, "Service.RuntimeDirectory")
    assert Path(cfg.control_socket.path).parent == runtime
    assert cfg.control_socket.group in _one(s, "Service.SupplementaryGroups").split()
    states = [Path("/var/lib") / d for d in _one(s, "Service.StateDirectory").split()]
    assert Path(cfg.record.directory) in states
    assert cfg.hal.backend == "can"
    assert not cfg.daemon.start_enabled  # coils off after every (re)start
    assert cfg.realtime.sched_fifo_priority <= int(_one(s, "Service.LimitRTPRIO"))


def test_unit_permits_can_unix_and_real_time() -> None:
    s = _settings(UNIT)
    families = _one(s, "Service.RestrictAddressFamilies").split()
    assert not families[0].startswith("~"), "an allow list, not a deny list"
    assert {"AF_UNIX", "AF_CAN"} <= set(families)
    # RestrictRealtime=yes would forbid SCHED_FIFO: absent or explicitly no.
    assert all(v in {"no", "false", "0"} for v in s.get("Service.RestrictRealtime", []))
    rtprio = _one(s, "Service.LimitRTPRIO")
    assert rtprio.isdigit()
    assert 1 <= int(rtprio) <= 99
    assert _one(s, "Service.LimitMEMLOCK") == "infinity"
    bounding = set(_one(s, "Service.CapabilityBoundingSet").split())
    ambient = set(_one(s, "Service.AmbientCapabilities").split())
    assert bounding == ambient == {"CAP_SYS_NICE", "CAP_IPC_LOCK"}
    # The whole process must not be made real-time by the unit: the daemon does the loop.
    assert "Service.CPUSchedulingPolicy" not in s
    # The syscall allow list keeps what the real-time set-up calls.
    assert _one(s, "Service.SystemCallFilter") == "@system-service"


def test_unit_hardening() -> None:
    s = _settings(UNIT)
    expected = {
        "NoNewPrivileges": "yes",
        "ProtectSystem": "strict",
        "ProtectHome": "yes",
        "PrivateTmp": "yes",
        "PrivateDevices": "yes",
        "DevicePolicy": "closed",
        "ProtectKernelTunables": "yes",
        "ProtectKernelModules": "yes",
        "ProtectControlGroups": "yes",
        "LockPersonality": "yes",
        "MemoryDenyWriteExecute": "yes",
        "RestrictNamespaces": "yes",
        "RestrictSUIDSGID": "yes",
        "SystemCallArchitectures": "native",
    }
    for key, value in expected.items():
        assert _one(s, f"Service.{key}") == value, key
    # The CAN interface is in the host's namespace; user namespaces would void the caps.
    assert "Service.PrivateNetwork" not in s
    assert "Service.PrivateUsers" not in s
    assert "sys-subsystem-net-devices-can0.device" in _one(s, "Unit.After").split()
    assert "network-online.target" not in " ".join(s.get("Unit.After", []))


@pytest.mark.process
@needs_analyze
def test_unit_security_exposure_is_low(tmp_path: Path) -> None:
    assert ANALYZE is not None
    root = _verify_root(tmp_path)
    (root / "etc/systemd/system/gripperd.service").write_text(UNIT.read_text())
    result = subprocess.run(
        [ANALYZE, "security", "--offline=yes", f"--root={root}", "gripperd.service"],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    if "--offline" in result.stderr and "unrecognized" in result.stderr:
        pytest.skip("systemd-analyze security --offline needs systemd >= 250")
    match = re.search(r"Overall exposure level for gripperd\.service: ([0-9.]+)", result.stdout)
    assert match, result.stdout + result.stderr
    assert float(match.group(1)) <= 2.5, result.stdout


def test_sysusers_file() -> None:
    lines = [
        line.split()
        for line in (SYSTEMD_DIR / "gripperd.sysusers").read_text().splitlines()
        if line.strip() and not line.startswith("#")
    ]
    kinds = {(fields[0], fields[1]) for fields in lines}
    assert {("u", "gripperd"), ("g", "gripperd-operators"), ("m", "gripperd")} <= kinds


@pytest.mark.skipif(
    shutil.which("systemd-sysusers") is None,
    reason="systemd-sysusers not installed (Debian: apt-get install systemd)",
)
@pytest.mark.process
def test_sysusers_creates_user_and_groups(tmp_path: Path) -> None:
    (tmp_path / "etc").mkdir()
    result = subprocess.run(
        ["systemd-sysusers", f"--root={tmp_path}", str(SYSTEMD_DIR / "gripperd.sysusers")],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    assert result.returncode == 0, result.stderr
    passwd = {line.split(":")[0]: line.split(":") for line in _lines(tmp_path / "etc/passwd")}
    group = {line.split(":")[0]: line.split(":") for line in _lines(tmp_path / "etc/group")}
    assert passwd["gripperd"][3] == group["gripperd"][2]  # primary group gripperd
    assert passwd["gripperd"][6].endswith("nologin")
    assert "gripperd" in group["gripperd-operators"][3].split(",")


def _lines(path: Path) -> list[str]:
    return [line for line in path.read_text().splitlines() if line]


def _networkd_keys() -> str:
    binary = next((Path(p) for p in NETWORKD_CANDIDATES if Path(p).exists()), None)
    if binary is None:
        pytest.skip("systemd-networkd not installed (Debian: apt-get install systemd)")
    return binary.read_bytes().decode("latin-1")


def _with_commented_keys(path: Path, tmp_path: Path) -> Path:
    """The file with ``#Key=value`` lines (the commented variants) uncommented."""
    text = re.sub(r"^#(?=[A-Z][A-Za-z]+=)", "", path.read_text(), flags=re.MULTILINE)
    out = tmp_path / path.name
    out.write_text(text)
    return out


@pytest.mark.parametrize("name", ["80-vcan.netdev", "80-vcan.network", "80-can0.network"])
def test_networkd_files_use_known_keys(name: str, tmp_path: Path) -> None:
    """Every Section.Key, the commented FD variant's too, is in networkd's own key table."""
    known = _networkd_keys()
    settings = _settings(_with_commented_keys(SYSTEMD_DIR / name, tmp_path))
    assert settings
    for key in settings:
        assert key in known, f"{name}: {key} is not a systemd-networkd setting"


def test_networkd_files_content(tmp_path: Path) -> None:
    netdev = _settings(SYSTEMD_DIR / "80-vcan.netdev")
    assert (_one(netdev, "NetDev.Kind"), _one(netdev, "NetDev.Name")) == ("vcan", "vcan0")
    can0 = _settings(SYSTEMD_DIR / "80-can0.network")
    assert _one(can0, "Match.Name") == "can0"
    assert _one(can0, "CAN.BitRate") == "1M"
    assert _one(can0, "CAN.RestartSec") == "100ms"
    assert _one(can0, "Link.RequiredForOnline") == "no"
    assert "CAN.FDMode" not in can0  # the FD variant stays commented
    fd = _settings(_with_commented_keys(SYSTEMD_DIR / "80-can0.network", tmp_path))
    assert (_one(fd, "CAN.FDMode"), _one(fd, "CAN.DataBitRate")) == ("yes", "5M")
