"""Bandwidth allocators of thesis Ch. 7 (entry points ``drhc_env.allocators``).

``equal`` (eq. 7.40) and ``mismatch`` (Algorithm 7.1).
"""
