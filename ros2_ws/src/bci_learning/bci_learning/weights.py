"""Network weights on the wire: flat float32 arrays with names and shapes, never pickles.

numpy only: the acting nodes check and read the weights the learners publish without torch.
The torch side (a module's state_dict to and from these arrays) is nets.py.
"""
import numpy as np


class WeightsLayoutError(ValueError):
    pass


def flat(params: dict) -> tuple:
    """(names, shapes, data) of named arrays, in order: what a Weights message carries."""
    names = list(params)
    shapes = [tuple(np.shape(params[n])) for n in names]
    data = np.concatenate([np.asarray(params[n], np.float32).ravel() for n in names])
    return names, shapes, data


def message_fields(weights: tuple) -> tuple:
    """(names, shapes, data) -> (names, ndims, shapes, data) as a Weights message carries them:
    one flat list of every shape's dimensions, and how many belong to each name."""
    names, shapes, data = weights
    return list(names), [len(s) for s in shapes], [int(d) for s in shapes for d in s], data


def unflatten(layout: dict, names, ndims, shapes_flat, data) -> dict:
    """Named float32 arrays from a Weights message's fields; raises WeightsLayoutError unless
    they match `layout` ({name: shape}, in order) exactly and every value is finite."""
    if list(names) != list(layout):
        raise WeightsLayoutError(f"parameter names {list(names)} do not match {list(layout)}")
    if len(ndims) != len(names) or sum(ndims) != len(shapes_flat):
        raise WeightsLayoutError("ndims/shapes do not describe every parameter")
    data = np.asarray(data, dtype=np.float32)
    if not np.all(np.isfinite(data)):
        raise WeightsLayoutError("weights contain NaN or inf")
    shapes, dim_at = [], 0
    for name, nd in zip(names, ndims):
        shapes.append(tuple(int(s) for s in shapes_flat[dim_at:dim_at + nd]))
        dim_at += nd
        if shapes[-1] != tuple(layout[name]):
            raise WeightsLayoutError(f"{name}: shape {shapes[-1]}, expected {tuple(layout[name])}")
    sizes = [int(np.prod(shape)) for shape in shapes]
    if sum(sizes) != len(data):
        raise WeightsLayoutError(f"{len(data)} values for {sum(sizes)} parameters")
    params, offset = {}, 0
    for name, shape, size in zip(names, shapes, sizes):
        params[name] = data[offset:offset + size].reshape(shape).copy()
        offset += size
    return params


def input_layout(obs_dim: int) -> dict:
    """The input scaling every network carries with its weights (nets.register_input_scaling)."""
    return {"obs_center": (obs_dim,), "obs_scale": (obs_dim,)}


def scaled_input_numpy(params: dict, obs) -> np.ndarray:
    """Inputs scaled to [-1, 1] as nets.scale_input does, for a batch (or one) observation."""
    obs = np.asarray(obs, np.float32).reshape(-1, len(params["obs_center"]))
    return (obs - params["obs_center"]) / params["obs_scale"]
