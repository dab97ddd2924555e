"""ipp's Hydra configs (config groups as folders of YAML files). Importing the package (Hydra does, to compose
``pkg://ipp.conf``) stores the typed schema of the configuration in Hydra's ConfigStore (:mod:`ipp.schema`,
:mod:`ipp.registry`)."""

from ipp.registry import register

register()
