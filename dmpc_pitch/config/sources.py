"""Parameters files and ``-p`` arguments, resolved for one node as ROS 2 resolves them.

A ROS 2 command line gives a node its parameters from ``--params-file FILE`` and
``-p [node:]name:=value`` arguments (inside ``--ros-args``). rcl collects them, in
command-line order, into one table of node-name keys (``/**``, ``controller``,
``/ns/controller``, ``/**/controller`` ...); a later value under the same key replaces
an earlier one, and rclpy then applies, in the order in which each key FIRST appeared,
every key that matches the node's fully qualified name (``/*`` one name token, ``/**``
any number). So a value given later can still lose: ``-p Tr_s:=2.0`` (key ``/**``)
after a file whose ``/**`` section came before its ``controller`` section does not
change the controller's Tr_s. ``Resolved.shadowed`` lists such values, and the nodes
and the launcher refuse them in one line instead of starting silently with another value.

Scalars are typed as rcl's YAML parser types them (quoted: text; true/false/yes/no/on/off:
bool; a decimal integer: int; a number: float; .nan/.inf; else text). rcl drops a later
value whose type differs from the earlier one (a string after a float); here the later
value is kept, so that validation refuses it by name instead of the node running with
the earlier one.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..core.params import ParameterError

_BOOL_TRUE = {"y", "Y", "yes", "Yes", "YES", "true", "True", "TRUE", "on", "On", "ON"}
_BOOL_FALSE = {"n", "N", "no", "No", "NO", "false", "False", "FALSE", "off", "Off", "OFF"}
_INT = re.compile(r"[-+]?[0-9]+")
_FLOAT = re.compile(r"[-+]?(\.[0-9]+|[0-9]+(\.[0-9]*)?)([eE][-+]?[0-9]+)?")
_SPECIAL = {".nan": float("nan"), ".NaN": float("nan"), ".NAN": float("nan"),
            ".inf": float("inf"), ".Inf": float("inf"), ".INF": float("inf"),
            "-.inf": float("-inf"), "-.Inf": float("-inf"), "-.INF": float("-inf"),
            "+.inf": float("inf")}
WILDCARD = "/**"


def scalar(text: str, quoted: bool = False) -> Any:
    """A YAML scalar typed as rcl types it (module doc)."""
    if quoted:
        return text
    if text in _BOOL_TRUE:
        return True
    if text in _BOOL_FALSE:
        return False
    if _INT.fullmatch(text):
        return int(text)
    if text in _SPECIAL:
        return _SPECIAL[text]
    if _FLOAT.fullmatch(text):
        return float(text)
    return text


def _value(node) -> Any:
    """A composed YAML node (scalar or sequence of scalars) as a Python value."""
    import yaml

    if isinstance(node, yaml.ScalarNode):
        return scalar(node.value, quoted=node.style in ("'", '"'))
    if isinstance(node, yaml.SequenceNode):
        return [_value(n) for n in node.value]
    raise ParameterError("expected a value or a list of values")


def parse_value(text: str) -> Any:
    """The value of a ``-p name:=value`` argument (YAML, typed as rcl types it)."""
    import yaml

    try:
        root = yaml.compose(text) if text.strip() else None
        return _value(root) if root is not None else ""
    except (yaml.YAMLError, ParameterError):
        return text


@dataclass(frozen=True)
class Entry:
    """One value given for one parameter under one node-name key."""

    key: str          # node-name key as written (rcl's)
    name: str         # parameter name (nested YAML names joined by '.')
    value: Any
    source: str       # where it came from: a file path, or '-p ...', '--param ...'
    order: int        # position on the command line (later = larger)
    in_file: bool = False

    @property
    def wildcard(self) -> bool:
        """The key may match several nodes ('/**', '/*/x', ...)."""
        return "*" in self.key

    def where(self) -> str:
        if not self.in_file:
            return self.source
        key = "all nodes" if self.key == WILDCARD else self.key
        return f"{self.source} ({key})"


#: a params file larger than this is refused before it is read (a 50 MB file of unknown
#: keys once kept a node busy for minutes at start-up)
MAX_PARAMS_FILE_BYTES = 1_000_000


def _refuse_duplicates(mapping, path: Path, what: str, prefix: str) -> None:
    """A key twice in one YAML mapping (YAML keeps the last silently): ParameterError naming
    the key and both lines."""
    seen: dict[str, int] = {}
    for k, _v in mapping.value:
        line = k.start_mark.line + 1
        if k.value in seen:
            raise ParameterError(f"params file {path}: {what} {prefix}{k.value!s} twice (lines "
                                 f"{seen[k.value]} and {line}); expected each key once")
        seen[k.value] = line


def key_matches(key: str, node_fqn: str) -> bool:
    """rclpy's rule: '/*' matches one '/name' token, '/**' any number (a regex over the FQN)."""
    k = key if key.startswith("/") else "/" + key
    pattern = "".join(re.escape(part) if part not in ("/*", "/**") else part
                      for part in re.split(r"(/\*\*|/\*)", k))
    pattern = pattern.replace("/**", r"(/\w+)*").replace("/*", r"(/\w+)")
    return re.fullmatch(pattern, node_fqn) is not None


@dataclass
class Resolved:
    """The values one node receives: name -> the winning Entry, and what lost."""

    values: dict[str, Entry] = field(default_factory=dict)
    #: name -> (winning entry, later entry that lost to it with another value)
    shadowed: dict[str, tuple[Entry, Entry]] = field(default_factory=dict)

    def plain(self) -> dict[str, Any]:
        return {n: e.value for n, e in self.values.items()}


class ParamSources:
    """The parameter entries of a command line, in order (module doc)."""

    def __init__(self):
        self.entries: list[Entry] = []
        self._first_seen: dict[str, int] = {}       # key -> order of its first appearance

    def add_value(self, key: str, name: str, value: Any, source: str) -> None:
        """One value under a node-name key (``/**`` for every node), e.g. from a launcher option."""
        self._add(key, name, value, source)

    def _add(self, key: str, name: str, value: Any, source: str, in_file: bool = False) -> None:
        order = len(self.entries)
        self._first_seen.setdefault(key, order)
        self.entries.append(Entry(key, name, value, source, order, in_file))

    # -- inputs ----------------------------------------------------------------------
    def add_file(self, path: str | Path) -> None:
        """A ROS 2 params file; ParameterError (one line) if it cannot be read as one."""
        import yaml

        path = Path(path)
        try:
            size = path.stat().st_size
            if size > MAX_PARAMS_FILE_BYTES:
                raise ParameterError(f"params file {path}: {size / 1e6:.1f} MB; expected a params file of "
                                     f"at most {MAX_PARAMS_FILE_BYTES // 1000} kB (the package's own are "
                                     f"under 10 kB)")
            data = path.read_bytes()
        except OSError as exc:
            raise ParameterError(f"params file {path}: cannot read it ({exc.strerror or exc})") from None
        try:
            text = data.decode("utf-8")
        except UnicodeDecodeError as exc:
            raise ParameterError(f"params file {path}: not UTF-8 text (byte 0x{data[exc.start]:02x} "
                                 f"at offset {exc.start}); expected a YAML file") from None
        try:
            root = yaml.compose(text)
        except yaml.YAMLError as exc:
            raise ParameterError(f"params file {path}: not valid YAML "
                                 f"({str(exc).splitlines()[0]})") from None
        if root is None:
            return
        if not isinstance(root, yaml.MappingNode):
            raise ParameterError(f"params file {path}: expected a mapping of node names to "
                                 "ros__parameters")
        self._nodes(root, "", path)

    def _nodes(self, mapping, prefix: str, path: Path) -> None:
        import yaml

        _refuse_duplicates(mapping, path, "node section", prefix)
        for k, v in mapping.value:
            key = f"{prefix}/{k.value}" if prefix else str(k.value)
            if not isinstance(v, yaml.MappingNode):
                raise ParameterError(f"params file {path}: section {key!r} has no ros__parameters")
            names = [kk.value for kk, _ in v.value]
            if "ros__parameters" in names:
                for kk, vv in v.value:
                    if kk.value == "ros__parameters":
                        self._params(vv, key, "", path)
            else:                                   # a namespace: node sections inside
                self._nodes(v, key, path)

    def _params(self, mapping, key: str, prefix: str, path: Path) -> None:
        import yaml

        if isinstance(mapping, yaml.ScalarNode) and mapping.value in ("", "~", "null"):
            return
        if not isinstance(mapping, yaml.MappingNode):
            raise ParameterError(f"params file {path}: {key}: ros__parameters must be a mapping")
        _refuse_duplicates(mapping, path, f"{key}: parameter", prefix)
        for k, v in mapping.value:
            name = f"{prefix}{k.value}"
            if isinstance(v, yaml.MappingNode):
                self._params(v, key, name + ".", path)
                continue
            try:
                value = _value(v)
            except ParameterError as exc:
                raise ParameterError(f"params file {path}: {key}: {name}: {exc}") from None
            self._add(key, name, value, str(path), in_file=True)

    def add_arg(self, text: str) -> None:
        """One ``-p`` argument: ``name:=value`` (every node) or ``node:name:=value``."""
        lhs, sep, rhs = text.partition(":=")
        if not sep or not lhs:
            raise ParameterError(f"-p {text!r}: expected name:=value or node:name:=value")
        node, _, name = lhs.rpartition(":")
        self._add(node or WILDCARD, name, parse_value(rhs), f"-p {text}")

    @classmethod
    def from_ros_args(cls, args: list[str]) -> ParamSources:
        """The ``--params-file`` and ``-p`` entries inside the ``--ros-args`` sections of ``args``."""
        src = cls()
        in_ros = False
        it = iter(args)
        for a in it:
            if a == "--ros-args":
                in_ros = True
            elif a == "--":
                in_ros = False
            elif in_ros and a == "--params-file":
                src.add_file(next(it, ""))
            elif in_ros and a in ("-p", "--param"):
                src.add_arg(next(it, ""))
        return src

    # -- resolution ----------------------------------------------------------------
    def resolve(self, node_fqn: str) -> Resolved:
        """What the node ``node_fqn`` (e.g. '/controller') receives (module doc)."""
        if not node_fqn.startswith("/"):
            node_fqn = "/" + node_fqn
        matching = [e for e in self.entries if key_matches(e.key, node_fqn)]
        last_under_key: dict[tuple[str, str], Entry] = {}
        for e in matching:                                   # later replaces earlier, per key
            last_under_key[(e.key, e.name)] = e
        out = Resolved()
        for e in sorted(last_under_key.values(), key=lambda e: (self._first_seen[e.key], e.order)):
            out.values[e.name] = e                           # keys applied in first-seen order
        latest: dict[str, Entry] = {}
        for e in matching:
            latest[e.name] = e
        for name, e in latest.items():
            win = out.values[name]
            if e is not win and e.value != win.value:
                out.shadowed[name] = (win, e)
        return out


def shadow_error(name: str, win: Entry, lost: Entry) -> str:
    """One line: a later value that ROS 2's precedence gives no effect."""
    return (f"{name} = {lost.value!r} from {lost.where()} has no effect: {win.where()}, which sets "
            f"{name} = {win.value!r}, takes precedence (a node's own section, or a key seen first, "
            f"wins in ROS 2); set it in that section or as -p NODE:{name}:=VALUE")
