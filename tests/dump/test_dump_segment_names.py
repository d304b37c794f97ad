"""shmtf-dump --segment: a name copied from ``ls /dev/shm`` is answered with the name to use."""

from __future__ import annotations

import subprocess
import sys


def dump(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "shmtf.tools.dump", *args],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )


def test_a_dev_shm_path_is_refused_with_the_name_to_give_instead():
    res = dump("--segment", "/dev/shm/shmtf_domain_7")
    assert res.returncode == 2
    last = res.stderr.strip().splitlines()[-1]
    assert "invalid segment name '/dev/shm/shmtf_domain_7'" in last
    assert last.endswith("(a segment is named without /dev/shm/: --segment shmtf_domain_7)")


def test_other_invalid_names_get_no_such_hint():
    res = dump("--segment", "/tmp/shmtf_domain_7")
    assert res.returncode == 2
    assert "invalid segment name" in res.stderr and "/dev/shm/" not in res.stderr
