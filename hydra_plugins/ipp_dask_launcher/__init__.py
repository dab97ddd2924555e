"""ipp's Hydra launcher for a Dask distributed cluster (``hydra/launcher=dask``): :mod:`.dask_launcher`.

It lives in Hydra's ``hydra_plugins`` namespace package because Hydra instantiates only launchers found there
(there is deliberately no ``hydra_plugins/__init__.py``: other plug-ins share the namespace)."""
