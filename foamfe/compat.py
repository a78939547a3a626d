"""What differs between the supported Python versions (3.10 and later)."""

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10: the same parser as the tomli package
    import tomli as tomllib

__all__ = ["tomllib"]
