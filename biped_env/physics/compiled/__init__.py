"""The compiled simulator: the reference integrator's algorithm in numba, one call per st.

May import: :mod:`biped_env.physics`, :mod:`biped_env.util`, numpy and numba.
"""
