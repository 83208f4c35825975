"""Network weights as flat float32 arrays with names and shapes (never pickles)."""
import numpy as np
import torch


class WeightsLayoutError(ValueError):
    pass


def register_input_scaling(module: torch.nn.Module, obs_low, obs_high) -> None:
    """Inputs scaled to [-1, 1] by the task's observation bounds: constants kept as buffers,
    so they travel with the weights."""
    low, high = torch.as_tensor(obs_low, dtype=torch.float32), torch.as_tensor(obs_high, dtype=torch.float32)
    module.register_buffer("obs_center", (high + low) / 2)
    module.register_buffer("obs_scale", torch.clamp((high - low) / 2, min=1e-6))


def scale_input(module: torch.nn.Module, obs: torch.Tensor) -> torch.Tensor:
    return (obs - module.obs_center) / module.obs_scale


def scaled_input_numpy(params: dict, obs) -> np.ndarray:
    """scale_input in numpy from a state_dict, for a batch (or one) observation."""
    obs = np.asarray(obs, np.float32).reshape(-1, len(params["obs_center"]))
    return (obs - params["obs_center"]) / params["obs_scale"]


def numpy_params(module: torch.nn.Module) -> dict:
    """A copy of the state_dict as numpy arrays, for numpy inference."""
    return {k: v.detach().cpu().numpy().copy() for k, v in module.state_dict().items()}


def flatten(module: torch.nn.Module) -> tuple:
    """(names, shapes, data) of every tensor in the module's state_dict, in order."""
    state = module.state_dict()
    names = list(state)
    shapes = [tuple(state[n].shape) for n in names]
    data = np.concatenate([state[n].detach().cpu().numpy().astype(np.float32).ravel() for n in names])
    return names, shapes, data


def unflatten_into(module: torch.nn.Module, names, ndims, shapes_flat, data) -> None:
    """Load flat arrays into `module`; refuses (and changes nothing) unless the layout matches."""
    state = module.state_dict()
    if list(names) != list(state):
        raise WeightsLayoutError(f"parameter names {list(names)} do not match {list(state)}")
    if len(ndims) != len(names) or sum(ndims) != len(shapes_flat):
        raise WeightsLayoutError("ndims/shapes do not describe every parameter")
    data = np.asarray(data, dtype=np.float32)
    if not np.all(np.isfinite(data)):
        raise WeightsLayoutError("weights contain NaN or inf")
    shapes, dim_at = [], 0
    for name, nd in zip(names, ndims):
        shapes.append(tuple(int(s) for s in shapes_flat[dim_at:dim_at + nd]))
        dim_at += nd
        if shapes[-1] != tuple(state[name].shape):
            raise WeightsLayoutError(f"{name}: shape {shapes[-1]}, expected {tuple(state[name].shape)}")
    sizes = [int(np.prod(shape)) for shape in shapes]
    if sum(sizes) != len(data):
        raise WeightsLayoutError(f"{len(data)} values for {sum(sizes)} parameters")
    new, offset = {}, 0
    for name, shape, size in zip(names, shapes, sizes):
        new[name] = torch.from_numpy(data[offset:offset + size].reshape(shape).copy()).to(state[name].dtype)
        offset += size
    module.load_state_dict(new)
