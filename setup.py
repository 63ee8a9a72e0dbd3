# The cffi extension is declared here because setuptools reads cffi_modules only
# from setup(); everything else is in pyproject.toml.
from setuptools import setup

setup(cffi_modules=["csrc/build_ffi.py:ffibuilder"])
