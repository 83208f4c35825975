"""A disk that fills: a tmpfs of its own, for the tests of what the run does when there is no
room left (mounting needs root, as the multi-host tests' network namespaces do; CI has it)."""
import contextlib
import pathlib
import shutil
import subprocess


class SmallDisk:
    def __init__(self, path: pathlib.Path):
        self.path = path
        self._filler = path / "filler"

    def free(self) -> int:
        return shutil.disk_usage(self.path).free

    def leave(self, free_bytes: int) -> None:
        """Fill it up to about free_bytes of room (to a page)."""
        self.make_room()
        self._filler.write_bytes(bytes(max(0, self.free() - free_bytes)))

    def make_room(self) -> None:
        self._filler.unlink(missing_ok=True)


@contextlib.contextmanager
def small_disk(path: pathlib.Path, size_bytes: int = 32 * 2 ** 20, read_only: bool = False):
    path.mkdir(parents=True, exist_ok=True)
    options = f"size={size_bytes}" + (",ro" if read_only else "")
    subprocess.run(["mount", "-t", "tmpfs", "-o", options, "tmpfs", str(path)], check=True, capture_output=True)
    try:
        yield SmallDisk(path)
    finally:
        subprocess.run(["umount", "--lazy", str(path)], check=False)
