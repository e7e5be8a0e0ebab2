"""Which onnxruntime execution providers a run asks for: the provider policy, in one place."""
from __future__ import annotations

from pvamvs.core.errors import InputError

PROVIDERS = {
    "cpu": "CPUExecutionProvider",
    "cuda": "CUDAExecutionProvider",
    "openvino": "OpenVINOExecutionProvider",
}


def choose_providers(provider: str = "auto") -> list[str]:
    """``auto``: CUDA when this onnxruntime offers it, else CPU."""
    import onnxruntime as ort

    available = ort.get_available_providers()
    if provider == "auto":
        return [PROVIDERS["cuda"], PROVIDERS["cpu"]] if PROVIDERS["cuda"] in available else [PROVIDERS["cpu"]]
    name = PROVIDERS.get(provider)
    if name is None:
        raise InputError(None, f"unknown provider {provider!r} (choose auto, {', '.join(PROVIDERS)})")
    if name not in available:
        raise InputError(None, f"provider {provider} is not available in this onnxruntime (has: {', '.join(available)})")
    return [name] if name == PROVIDERS["cpu"] else [name, PROVIDERS["cpu"]]
