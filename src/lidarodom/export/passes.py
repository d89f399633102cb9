"""Graph passes on exported ONNX models that change no number, only the work ONNX Runtime does.

``fold_even_pads``: the models' 'same' convolutions with even kernels pad one more
row/column at the end with an explicit ``F.pad`` before a symmetric convolution.
The TorchScript exporter writes that as a Pad whose amounts are computed at run
time (Constant -> Reshape -> Slice -> Transpose -> Cast), which neither ONNX
Runtime's pad fusion nor the quantiser can see through; in the int8 graph each
such Pad also costs a Quantize/Dequantize pair.  An ONNX Conv takes asymmetric
``pads`` itself, so the Pad folds into it.
"""

from __future__ import annotations

from typing import Any

from torch import nn

__all__ = ["fold_even_pads", "prune_dead_nodes"]


def _scope_prefix(module_path: str) -> str:
    """The node-name prefix the TorchScript exporter gives a module.

    features.3.0 -> /features/features.3/features.3.0/
    """
    parts = module_path.split(".")
    return "/" + "/".join(".".join(parts[: i + 1]) for i in range(len(parts))) + "/"


def _explicit_pads(model: nn.Module) -> dict[str, tuple[int, int, int, int]]:
    """Node-name prefix -> (left, right, top, bottom) of every conv module with an ``extra_pad``."""
    out = {}
    for path, module in model.named_modules():
        pad = getattr(module, "extra_pad", None)
        if isinstance(module, nn.Conv2d) and pad and any(pad):
            out[_scope_prefix(path)] = tuple(int(v) for v in pad)
    return out


def fold_even_pads(proto: Any, model: nn.Module) -> int:
    """Fold each module's explicit zero Pad into the Conv that reads it (in place); how many were folded."""
    pads = _explicit_pads(model)
    consumers: dict[str, list] = {}
    for node in proto.graph.node:
        for name in node.input:
            consumers.setdefault(name, []).append(node)
    folded = 0
    for node in list(proto.graph.node):
        if node.op_type != "Pad":
            continue
        prefix = next((p for p in pads if node.name.startswith(p)), None)
        readers = consumers.get(node.output[0], [])
        if (
            prefix is None
            or len(readers) != 1
            or readers[0].op_type != "Conv"
            or not readers[0].name.startswith(prefix)
        ):
            continue
        if any(a.name == "mode" and a.s not in (b"", b"constant") for a in node.attribute) or (
            len(node.input) > 2 and node.input[2]
        ):
            continue  # only zero padding folds
        left, right, top, bottom = pads[prefix]
        conv = readers[0]
        attr = next((a for a in conv.attribute if a.name == "pads"), None)
        begin_h, begin_w, end_h, end_w = list(attr.ints) if attr is not None else [0, 0, 0, 0]
        new = [begin_h + top, begin_w + left, end_h + bottom, end_w + right]
        if attr is None:
            from onnx import helper

            conv.attribute.append(helper.make_attribute("pads", new))
        else:
            del attr.ints[:]
            attr.ints.extend(new)
        conv.input[0] = node.input[0]
        proto.graph.node.remove(node)
        folded += 1
    if folded:
        prune_dead_nodes(proto)
    return folded


def prune_dead_nodes(proto: Any) -> None:
    """Remove nodes none of whose outputs is read (the Pad amounts' computation), and unused initializers."""
    graph = proto.graph
    outputs = {o.name for o in graph.output}
    while True:
        used = {name for node in graph.node for name in node.input} | outputs
        dead = [n for n in graph.node if not any(o in used for o in n.output)]
        if not dead:
            break
        for node in dead:
            graph.node.remove(node)
    used = {name for node in graph.node for name in node.input}
    for init in [t for t in graph.initializer if t.name not in used]:
        graph.initializer.remove(init)
