"""The MJCF models of the built-in environments. pyproject.toml installs this folder as the
package `envs.assets`, so `envs.assets_dir()` finds it through importlib.resources in an editable
or a normal install alike."""
