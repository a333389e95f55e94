"""Run configurations: the key schema, TOML reading and writing, and validation.

Nothing in the numerics imports this package; the entry points (the API, the CLI) do.
"""

from .loader import load_config as load_config
from .loader import parse_set as parse_set
from .loader import to_toml as to_toml
from .schema import Key as Key
from .schema import flat_float_keys as flat_float_keys
from .schema import get_value as get_value
from .schema import key_named as key_named
from .schema import keys as keys
from .schema import parse_name as parse_name
from .validation import check_speed_range as check_speed_range
from .validation import check_values as check_values
from .validation import require_x64 as require_x64
from .validation import validate as validate
