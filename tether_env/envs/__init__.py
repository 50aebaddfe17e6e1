"""Gymnasium environments: :mod:`.atmotether` (``AtmoTether-v0``) and its renderer."""
