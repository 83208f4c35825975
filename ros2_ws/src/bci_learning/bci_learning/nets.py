"""The torch side of the networks' weights: input scaling kept as buffers, a module's
state_dict as the named numpy arrays that weights.py puts on the wire, the learners'
checkpoint files (tensors and plain values, loaded with weights_only=True), and torch on one
thread as the learner nodes run it."""
import contextlib
import pathlib
import shutil

import torch

from .weights import flat


@contextlib.contextmanager
def one_thread():
    """torch on one thread inside (as a context or a decorator), the caller's thread count after:
    sums over two threads round differently, and thousands of updates then take another path
    (on an AMD EPYC, seed 0 at C = 0.8 / 1000 ended at pi_HF SPL 0.556 on two, 0.935 on one)."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(threads)


def register_input_scaling(module: torch.nn.Module, obs_low, obs_high) -> None:
    """Inputs scaled to [-1, 1] by the task's observation bounds: constants kept as buffers,
    so they travel with the weights."""
    low, high = torch.as_tensor(obs_low, dtype=torch.float32), torch.as_tensor(obs_high, dtype=torch.float32)
    module.register_buffer("obs_center", (high + low) / 2)
    module.register_buffer("obs_scale", torch.clamp((high - low) / 2, min=1e-6))


def scale_input(module: torch.nn.Module, obs: torch.Tensor) -> torch.Tensor:
    return (obs - module.obs_center) / module.obs_scale


def numpy_params(module: torch.nn.Module) -> dict:
    """A copy of the state_dict as numpy arrays, for numpy inference."""
    return {k: v.detach().cpu().numpy().copy() for k, v in module.state_dict().items()}


def flatten(module: torch.nn.Module) -> tuple:
    """(names, shapes, data) of every tensor in the module's state_dict, in order."""
    return flat(numpy_params(module))


def layout_of(module: torch.nn.Module) -> dict:
    """{name: shape} of the state_dict, in order: what weights.unflatten checks a message against."""
    return {k: tuple(v.shape) for k, v in module.state_dict().items()}


def save_checkpoint(run_dir: str, name: str, checkpoint: dict) -> None:
    """Written to a temporary file and renamed: a killed learner never leaves half a checkpoint.
    One that cannot be written (a full disk) raises OSError naming it, and the last one stays."""
    if not run_dir:
        return
    path = pathlib.Path(run_dir, name)
    tmp = path.with_suffix(".tmp")
    try:
        torch.save(checkpoint, tmp)
        tmp.replace(path)
    except (OSError, RuntimeError) as err:  # torch's writer reports a full disk as a RuntimeError
        tmp.unlink(missing_ok=True)
        kept = "the last one is kept" if path.exists() else "there is none before it"
        raise OSError(f"could not write {path} ({shutil.disk_usage(path.parent).free / 2**20:.1f} MiB free "
                      f"on its disk; {kept}): {str(err).splitlines()[0]}") from err


def claim_checkpoint(run_dir: str, name: str, resume: str) -> None:
    """Raise ValueError if run_dir holds a checkpoint `name` from before that the learner would
    write over (started by hand on a finished run's parameters), unless it resumes from that file."""
    path = pathlib.Path(run_dir, name)
    if run_dir and path.exists() and not (resume and pathlib.Path(resume).resolve() == path.resolve()):
        raise ValueError(f"run_dir {run_dir} already holds {name}, which this learner would write over; "
                         f"give it a new run_dir, or resume:={path} to go on from it")


def load_checkpoint(path, *keys: str) -> dict:
    """A checkpoint holding `keys`; a file that is anything else raises ValueError naming it,
    and nothing in it is unpickled."""
    try:
        checkpoint = torch.load(path, weights_only=True)
    except Exception as err:
        # torch's own message advises weights_only=False, which would run whatever the file holds
        raise ValueError(f"{path} is not a checkpoint (torch.load with weights_only=True refused it: "
                         f"{type(err).__name__})") from None
    missing = [k for k in keys if not isinstance(checkpoint, dict) or k not in checkpoint]
    if missing:
        raise ValueError(f"{path} is not a checkpoint of this kind (it lacks {', '.join(missing)})")
    return checkpoint


@contextlib.contextmanager
def restoring(what: str):
    """A checkpoint of another learner or another network size fails as one ValueError, not as
    whichever KeyError or size mismatch torch meets first."""
    try:
        yield
    except (KeyError, RuntimeError, TypeError, ValueError, AttributeError) as err:
        raise ValueError(f"not a checkpoint of {what} with this configuration ({type(err).__name__}: {err})") from None
