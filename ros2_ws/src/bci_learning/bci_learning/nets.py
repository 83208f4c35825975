"""The torch side of the networks' weights: input scaling kept as buffers, and a module's
state_dict as the named numpy arrays that weights.py puts on the wire."""
import torch

from .weights import flat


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
