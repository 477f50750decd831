"""Datasets and DataModules: the built-in synthetic scenes (:mod:`htmnet.data.synthetic`) and
TransCG, ClearGrasp, STD, ClearPose (one module each, over :mod:`htmnet.data.real`).

Import the module you need (``htmnet.data.io``, ``htmnet.data.preprocess``, ...): this package
imports nothing itself, so that inference (``htmnet.load``, ``predict.py``) reads frames without
loading Lightning's DataModules or the scene generator.
"""
