"""The ``pva-infer``, ``pva-fuse`` and ``pva-demo`` commands: thin layers over :mod:`pvamvs.pipeline`."""
