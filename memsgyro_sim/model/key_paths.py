"""Read and change one value of a raw device mapping (parsed YAML) by its key path.

A key path names a value the way the device file nests it, parts joined by dots:
`environment.pressure`, `gyro.sense.dc_bias`, `beams.0.width` (list index),
`beams.beam_left.width` or `beams[name=beam_left].width` (list element by its `name`),
`beams.*.width` (every element of a list or mapping), `body.outline.rectangle.x.1`
(element of a fixed-length vector). The device schema (`Device`) says which keys exist, so
a key that the file leaves at its default (e.g. `environment.pressure` in a file without
an `environment:` section) can be read and set too; an unknown key raises `BadKeyPath`
listing the valid keys at the level where the path went wrong.

Changes return a new mapping (the input is never modified); validate it with
`device_from_dict`. Three kinds of change (`CHANGES`): 'set' v replaces the value, 'add' d
sets value + d (an absolute change), 'relative' r sets value * (1 + r).
"""

from __future__ import annotations

import copy
import re
from typing import Annotated, Any, Iterator, Union, get_args, get_origin

from pydantic import BaseModel
from pydantic_core import PydanticUndefined

from memsgyro_sim.model.device import Device

WILDCARD = '*'
CHANGES = ('set', 'add', 'relative')
_TOKEN = re.compile(r'\[\s*(?:name\s*=\s*)?([^\]]*?)\s*\]|([^.\[\]]+)|(\.)')


class BadKeyPath(ValueError):
    """A key path that does not name a value of the device, or a change it cannot take."""


def parse_key_path(text: str) -> tuple[Union[str, int], ...]:
    """'beams[name=a].width' -> ('beams', 'a', 'width'); digits become list indices."""
    if not isinstance(text, str) or not text.strip():
        raise BadKeyPath(f'empty key path {text!r}; e.g. beams.*.width')
    parts: list[Union[str, int]] = []
    pos, expect_part = 0, True
    text = text.strip()
    while pos < len(text):
        m = _TOKEN.match(text, pos)
        if m is None:
            raise BadKeyPath(f'key path {text!r}: cannot read {text[pos:]!r}')
        bracket, word, dot = m.groups()
        if dot:
            if expect_part:
                raise BadKeyPath(f'key path {text!r}: empty part at character {pos}')
            expect_part = True
        else:
            if not expect_part and word is not None:
                raise BadKeyPath(f'key path {text!r}: missing "." before {word!r}')
            part = bracket if bracket is not None else word
            if not part:
                raise BadKeyPath(f'key path {text!r}: empty [] selector')
            parts.append(int(part) if part.isdigit() else part)
            expect_part = False
        pos = m.end()
    if expect_part:
        raise BadKeyPath(f'key path {text!r} ends with "."')
    return tuple(parts)


def path_text(parts) -> str:
    return '.'.join(map(str, parts))


# --- the schema beside the data ---------------------------------------------------------

def _options(ann) -> list:
    """The alternatives of a field type: Optional/Union flattened, Annotated stripped."""
    while get_origin(ann) is Annotated:
        ann = get_args(ann)[0]
    if get_origin(ann) is Union:
        return [o for a in get_args(ann) for o in _options(a) if o is not type(None)]
    return [ann]


def _is_model(ann) -> bool:
    return isinstance(ann, type) and issubclass(ann, BaseModel)


def _container(ann, node):
    """The option of `ann` that can hold `node` and has keys: a model, list, tuple or dict."""
    opts = [o for o in _options(ann) if _is_model(o) or get_origin(o) in (list, tuple, dict)]
    if isinstance(node, dict):
        opts = [o for o in opts if _is_model(o) or get_origin(o) is dict]
    elif isinstance(node, list):
        opts = [o for o in opts if get_origin(o) in (list, tuple)]
    elif node is not None:
        opts = []
    return opts[0] if opts else None


def _default(field) -> Any:
    """A field's default as raw data (a model default becomes its mapping), None if none."""
    d = field.default
    if d is PydanticUndefined:
        return None
    return d.model_dump() if isinstance(d, BaseModel) else copy.deepcopy(d)


def _unit(field) -> str:
    extra = field.json_schema_extra
    return extra.get('unit', '') if isinstance(extra, dict) else ''


def _children(ann, node, here: tuple, asked: str = '', unit: str = '') -> dict:
    """{key: (child node or None if absent, child type, SI unit)} of a container level;
    the elements of a list, tuple or mapping have the unit of the field that holds them."""
    kind = _container(ann, node)
    if kind is None:
        shown = '' if node is None else f' ({node!r})'
        raise BadKeyPath(f'{asked or path_text(here)}: {path_text(here)} is a value{shown}, '
                         f'it has no keys below it')
    if _is_model(kind):
        node = node or {}
        return {k: (node.get(k, _default(f)), f.annotation, _unit(f))
                for k, f in kind.model_fields.items()}
    args = get_args(kind)
    if get_origin(kind) is dict:
        node = node or {}
        return {k: (v, args[1], unit) for k, v in node.items()}
    node = node or []
    if get_origin(kind) is tuple:
        types = [args[0]] * len(node) if len(args) == 2 and args[1] is Ellipsis else list(args)
        return {i: (node[i] if i < len(node) else None, t, unit) for i, t in enumerate(types)}
    return {i: (v, args[0], unit) for i, v in enumerate(node)}


def _select(children: dict, part, here: tuple, model: bool) -> list:
    """The keys of `children` (of a model level if `model`) that one path part names."""
    keys = list(children)
    if part == WILDCARD:
        if model:
            raise BadKeyPath(f'{path_text(here + (part,))}: "*" selects the elements of a list '
                             f'or mapping; at {path_text(here) or "the top level"} give a key: '
                             f'{", ".join(keys)}')
        if not keys:
            raise BadKeyPath(f'{path_text(here + (part,))}: {path_text(here)} is empty, '
                             f'"*" matches nothing')
        return keys
    if part in children:
        return [part]
    if keys and isinstance(keys[0], int):
        names = {v[0].get('name'): i for i, v in children.items() if isinstance(v[0], dict)}
        names.pop(None, None)
        if part in names:
            return [names[part]]
        by_name = f', or an element name: {", ".join(map(str, names))}' if names else ''
        raise BadKeyPath(f'{path_text(here + (part,))}: {path_text(here)} has no element '
                         f'{part!r}; give an index 0..{len(keys) - 1}, "*"{by_name}')
    if not keys:
        raise BadKeyPath(f'{path_text(here + (part,))}: {path_text(here)} is empty')
    raise BadKeyPath(f'{path_text(here + (part,))}: no key {part!r} at '
                     f'{path_text(here) or "the top level"}; valid keys: '
                     f'{", ".join(map(str, keys))}')


def _walk(node, ann, parts: tuple, here: tuple = (),
          unit: str = '') -> Iterator[tuple[tuple, Any, Any, str]]:
    """(concrete path, current value or None, leaf type, unit) of every value the path names."""
    if not parts:
        yield here, node, ann, unit
        return
    children = _children(ann, node, here, path_text(here + parts[:1]), unit)
    for key in _select(children, parts[0], here, _is_model(_container(ann, node))):
        yield from _walk(*children[key][:2], parts[1:], here + (key,), children[key][2])


def resolve(data: dict, key_path: str) -> list[tuple[str, Any]]:
    """[(concrete path, current value)] of every value `key_path` names in the mapping.

    A value the file leaves out reads as the schema default (None where the default is
    taken from elsewhere, e.g. a film's pressure from the environment).
    """
    return [(path_text(p), v) for p, v, *_ in _walk(data, Device, parse_key_path(key_path))]


def unit_of(data: dict, key_path: str) -> str:
    """The SI unit the schema gives the value(s) `key_path` names ('' if it gives none)."""
    return next(_walk(data, Device, parse_key_path(key_path)))[3]


def get_value(data: dict, key_path: str) -> Any:
    """The one value `key_path` names; with a wildcard, their common value."""
    found = resolve(data, key_path)
    values = [v for _, v in found]
    if any(v != values[0] for v in values):
        raise BadKeyPath(f'{key_path}: the matches differ: '
                         + ', '.join(f'{p} = {v!r}' for p, v in found))
    return values[0]


# --- changes ----------------------------------------------------------------------------

def is_number(v) -> bool:
    """A YAML number: an int or a float, not a bool."""
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _takes_int(ann) -> bool:
    return any(o is int for o in _options(ann)) and not any(o is float for o in _options(ann))


def _new_value(path: tuple, old, ann, value, change: str):
    if change != 'set':
        if not is_number(old):
            raise BadKeyPath(f'{path_text(path)}: a change {change!r} needs a number to change, '
                             f'but the value is {old!r}; set the value instead')
        if not is_number(value):
            raise BadKeyPath(f'{path_text(path)}: change {value!r} is not a number')
        if change == 'relative' and old == 0:
            raise BadKeyPath(f'{path_text(path)}: its value is 0, which a relative change '
                             f'leaves at 0; change it by an absolute amount instead (abs:)')
        value = old * (1.0 + value) if change == 'relative' else old + value
    if _takes_int(ann) and is_number(value) and float(value).is_integer():
        return int(value)
    return value


def _assign(node: dict | list, parts: tuple, new) -> None:
    """Set node[parts...] = new, creating the mappings a default left out."""
    for i, key in enumerate(parts[:-1]):
        if isinstance(node, dict) and node.get(key) is None:
            nxt = parts[i + 1]
            node[key] = [] if isinstance(nxt, int) else {}
        node = node[key]
    if isinstance(node, list) and parts[-1] >= len(node):
        raise BadKeyPath(f'{path_text(parts)}: index out of range (the file gives '
                         f'{len(node)} elements)')
    node[parts[-1]] = new


def set_value(data: dict, key_path: str, value, change: str = 'set') -> dict:
    """A copy of the mapping with every value `key_path` names changed by `value`.

    change 'set': value; 'add': old + value; 'relative': old * (1 + value); each match is
    changed from its own old value. Integral results for integer fields are stored as int.
    """
    if change not in CHANGES:
        raise BadKeyPath(f'{key_path}: unknown change {change!r}; one of {", ".join(CHANGES)}')
    out = copy.deepcopy(data)
    for path, old, ann, _ in list(_walk(data, Device, parse_key_path(key_path))):
        _assign(out, path, _new_value(path, old, ann, value, change))
    return out


def valid_keys(data: dict, key_path: str = '') -> list:
    """The keys one level below `key_path` (the top level for ''), for help texts."""
    parts = parse_key_path(key_path) if key_path else ()
    path, node, ann, _ = next(_walk(data, Device, parts))
    return list(_children(ann, node, path))

