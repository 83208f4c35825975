"""The ROS_DOMAIN_ID of a run (launch.py): one that no other run on this machine holds, whichever
user started it. Stdlib only, so that it also runs on a bare interpreter (tests/test_domains.py)."""
import fcntl
import os
import pathlib


class DomainLease:
    """An flock per domain in LOCK_DIR, which every user can write, as /tmp: localhost discovery
    crosses users, so two users' runs must not share a domain either. BCI_DOMAIN_LOCK_DIR names
    another, for machines whose users each see a /tmp of their own (systemd's PrivateTmp)."""
    LOCK_DIR = pathlib.Path(os.environ.get("BCI_DOMAIN_LOCK_DIR", "/tmp/bci-domains"))

    def __init__(self, wanted=None):
        self.fd = None  # the open lock file while this run holds its domain
        lock_dir = self.LOCK_DIR
        lock_dir.mkdir(exist_ok=True)
        if lock_dir.stat().st_uid == os.getuid():  # mkdir's mode is cut by the umask; older launchers made it 755
            lock_dir.chmod(0o1777)
        # runs started together try different domains first; never 0, where ROS nodes started by hand talk
        start = 100 + os.getpid() % 100
        candidates = [wanted] if wanted is not None else [*range(start, 233), *range(1, start)]
        unwritable = 0
        for domain in candidates:
            try:  # read-only: flock needs no write access, so another user's lock file serves too
                self.fd = os.open(lock_dir / f"{domain}.lock", os.O_RDONLY | os.O_CREAT, 0o444)
            except PermissionError:  # a new lock file in a directory another user made 755
                unwritable += 1
                continue
            try:
                fcntl.flock(self.fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                self.domain = domain
                return
            except BlockingIOError:
                os.close(self.fd)
                self.fd = None
        if wanted is not None:  # joining a domain on purpose: sharing it is the point
            self.domain = wanted
            return
        if unwritable:
            raise RuntimeError(f"{lock_dir} is not writable by this user, and {unwritable} of the {len(candidates)} "
                               f"ROS domains have no lock file in it yet: its owner can run chmod 1777 {lock_dir}")
        raise RuntimeError(f"every one of the {len(candidates)} ROS domains is held by another run on this machine")
