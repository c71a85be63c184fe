"""README's node table matches what the nodes really declare.

The table (README.md, "Nodes, topics and parameters") has the columns
``| node | subscribes | publishes | services | parameters |``; the parameters cell lists
```name` (default)`` entries (```moirl.<option>``` stands for every ``moirl.*`` parameter).
The four nodes are started once, side by side, and asked over DDS: their parameters with
their defaults (rcl_interfaces ListParameters / GetParameters), their topics and services
(the ROS graph). Every difference fails, named.
"""

from __future__ import annotations

from contextlib import ExitStack
import os
from pathlib import Path
import re
import sys

import pytest
from rcl_interfaces.msg import ParameterType
from rcl_interfaces.srv import GetParameters, ListParameters, SetParameters
import rclpy
from rclpy._rclpy_pybind11 import NodeNameNonExistentError
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from ros_helpers import DISCOVERY_TIMEOUT_S, process, wait_for
import yaml

README = Path(__file__).resolve().parent.parent / 'README.md'
CONFIG = README.parent / 'config'
BIN = os.path.dirname(sys.executable)
NODES = ('sim_node', 'demo_recorder', 'irl_node', 'mpc_node', 'hand_guide', 'teach_ui')
#: Started with these on top of their params file: the page on any free port (8080 may be
#: taken on this machine); README's default is then checked against the params file.
OVERRIDES = {'teach_ui': {'port': 0}}
COLUMNS = ('node', 'subscribes', 'publishes', 'services', 'parameters')
#: Declared by rclpy for every node, not by ours.
IMPLICIT_PARAMETERS = {'use_sim_time', 'start_type_description_service'}
IMPLICIT_TOPICS = {'/rosout', '/parameter_events'}
IMPLICIT_SERVICES = {'describe_parameters', 'get_parameter_types', 'get_parameters',
                     'list_parameters', 'set_parameters', 'set_parameters_atomically',
                     'get_type_description'}
WILDCARD = re.compile(r'^(?P<prefix>[\w.]+\.)<\w+>$')  # `moirl.<option>`


# ------------------------------------------------------------------------------ README side
def _entries(cell: str) -> list[tuple[str, str | None]]:
    """(`name`, text of the parentheses right after it or None), in order."""
    out = []
    pos = 0
    while (m := re.compile(r'`([^`]+)`').search(cell, pos)):
        name, pos = m.group(1), m.end()
        rest = cell[pos:]
        paren = None
        if (p := re.match(r'\s*\(', rest)):
            depth, i = 0, p.end() - 1
            for j in range(i, len(rest)):
                depth += {'(': 1, ')': -1}.get(rest[j], 0)
                if depth == 0:
                    paren = rest[i + 1:j]
                    pos += j + 1
                    break
        out.append((name, paren))
    return out


def readme_table() -> dict[str, dict[str, str]]:
    """Return node -> {column: cell text} of README's node table."""
    lines = README.read_text(encoding='utf-8').splitlines()
    header = None
    rows = {}
    for line in lines:
        if not line.startswith('|'):
            header = None if rows else header
            continue
        cells = [c.strip() for c in line.strip().strip('|').split('|')]
        if header is None:
            if cells and cells[0] == 'node' and 'parameters' in cells[-1]:
                header = cells
            continue
        if set(''.join(cells)) <= set('-: '):
            continue  # the separator row
        name = cells[0].strip('`')
        rows[name] = dict(zip(COLUMNS, cells))
    assert rows, f'{README}: no table with the header {" | ".join(COLUMNS)}'
    return rows


def parse_default(text: str):
    """Return the value a README default stands for: '' and quoted strings, true/false, numbers."""
    t = re.split(r'\s+(?:=|;)\s*|,\s', text.strip())[0].strip()
    if t in ("''", '""'):
        return ''
    if t.lower() in ('true', 'false'):
        return t.lower() == 'true'
    try:
        return float(t)
    except ValueError:
        return t.strip('\'"')


def same_default(declared, documented) -> bool:
    if isinstance(declared, bool) or isinstance(documented, bool):
        return declared is documented
    if isinstance(declared, (int, float)):
        return isinstance(documented, float) and float(declared) == documented
    return declared == documented


# ------------------------------------------------------------------------------ node side
def parameter_value(value):
    kind = value.type
    return {ParameterType.PARAMETER_NOT_SET: lambda: None,
            ParameterType.PARAMETER_BOOL: lambda: value.bool_value,
            ParameterType.PARAMETER_INTEGER: lambda: value.integer_value,
            ParameterType.PARAMETER_DOUBLE: lambda: value.double_value,
            ParameterType.PARAMETER_STRING: lambda: value.string_value,
            ParameterType.PARAMETER_BOOL_ARRAY: lambda: list(value.bool_array_value),
            ParameterType.PARAMETER_INTEGER_ARRAY: lambda: list(value.integer_array_value),
            ParameterType.PARAMETER_DOUBLE_ARRAY: lambda: list(value.double_array_value),
            ParameterType.PARAMETER_STRING_ARRAY: lambda: list(value.string_array_value),
            }.get(kind, lambda: f'<type {kind}>')()


class Graph:
    """The test's node: asks the running nodes for their parameters, topics and services."""

    def __init__(self) -> None:
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node('readme_table_probe', context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)

    def spin(self) -> None:
        self.executor.spin_once(timeout_sec=0.02)

    def call(self, client, request):
        wait_for(client.service_is_ready, timeout=DISCOVERY_TIMEOUT_S + 20,
                 what=f'{client.srv_name}', spin=self.spin)
        future = client.call_async(request)
        wait_for(future.done, timeout=DISCOVERY_TIMEOUT_S, what=f'{client.srv_name} to answer',
                 spin=self.spin)
        return future.result()

    def parameters(self, node: str) -> dict[str, object]:
        names = self.call(self.node.create_client(ListParameters, f'/{node}/list_parameters'),
                          ListParameters.Request()).result.names
        names = sorted(set(names) - IMPLICIT_PARAMETERS)
        values = self.call(self.node.create_client(GetParameters, f'/{node}/get_parameters'),
                           GetParameters.Request(names=names)).values
        return {n: parameter_value(v) for n, v in zip(names, values)}

    def set_parameters(self, node: str, values: dict[str, object]) -> dict[str, tuple]:
        """Set each parameter to ``values[name]``; return name -> (successful, reason)."""
        names = [n for n, v in values.items() if v is not None]
        request = SetParameters.Request(parameters=[
            Parameter(n, value=values[n]).to_parameter_msg() for n in names])
        results = self.call(self.node.create_client(SetParameters, f'/{node}/set_parameters'),
                            request).results
        return {n: (r.successful, r.reason) for n, r in zip(names, results)}

    def endpoints(self, node: str) -> dict[str, set[str]]:
        try:
            subs = {t for t, _ in self.node.get_subscriber_names_and_types_by_node(node, '/')}
            pubs = {t for t, _ in self.node.get_publisher_names_and_types_by_node(node, '/')}
            service_names = self.node.get_service_names_and_types_by_node(node, '/')
        except NodeNameNonExistentError:
            # A node's services can answer before its name reaches this participant's graph
            # cache (they travel on different discovery topics): not known yet, so empty.
            subs, pubs, service_names = set(), set(), []
        prefix = f'/{node}/'
        services = {s.removeprefix(prefix) if s.startswith(prefix) else s
                    for s, _ in service_names}
        return {'subscribes': subs - IMPLICIT_TOPICS, 'publishes': pubs - IMPLICIT_TOPICS,
                'services': {f'~/{s}' if not s.startswith('/') else s
                             for s in services - IMPLICIT_SERVICES}}

    def close(self) -> None:
        self.executor.shutdown(timeout_sec=0)
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


def documented_endpoints(row: dict[str, str]) -> dict[str, tuple[set[str], set[str]]]:
    """Return column -> (names, names documented as conditional: '(if ...)' / '(only ...)')."""
    out = {}
    for column in ('subscribes', 'publishes', 'services'):
        names, conditional = set(), set()
        for name, paren in _entries(row[column]):
            if not (name.startswith('/') or name.startswith('~/')):
                continue  # e.g. a parameter named in a remark
            names.add(name)
            if paren and re.match(r'\s*(if|only)\b', paren):
                conditional.add(name)
        out[column] = (names, conditional)
    return out


def params_file_default(node: str, name: str):
    """Return parameter ``name``'s value in config/<node>.yaml."""
    (entry,) = yaml.safe_load((CONFIG / f'{node}.yaml').read_text()).values()
    return entry['ros__parameters'][name]


@pytest.fixture(scope='module')
def running(tmp_path_factory):
    """Start the nodes with their params files (the defaults), and get what they declare."""
    tmp = tmp_path_factory.mktemp('readme')
    graph = Graph()
    try:
        with ExitStack() as stack:
            # Started with config/<node>.yaml, which lists every default (test_params_files):
            # the files load, and what the nodes then declare must be README's defaults.
            procs = {name: stack.enter_context(process(
                [os.path.join(BIN, name), '--ros-args', '--params-file',
                 str(CONFIG / f'{name}.yaml'),
                 *(a for k, v in OVERRIDES.get(name, {}).items() for a in ('-p', f'{k}:={v}'))],
                log_path=tmp / f'{name}.log'))
                for name in NODES}
            declared = {}
            for name in NODES:
                if procs[name].poll() is not None:
                    raise AssertionError(f'{name} exited: {(tmp / f"{name}.log").read_text()}')
                declared[name] = graph.parameters(name)
                for key in OVERRIDES.get(name, {}):
                    declared[name][key] = params_file_default(name, key)
            # Each node is asked to set every parameter to the value it already has.
            set_results = {name: graph.set_parameters(name, declared[name]) for name in NODES}
            rows = readme_table()

            def endpoints_known() -> bool:
                # The graph fills in as discovery goes on: wait until every documented
                # (unconditional) topic and service is seen, or time out and compare anyway.
                for name in NODES:
                    live = graph.endpoints(name)
                    for column, (names, conditional) in documented_endpoints(
                            rows.get(name, dict.fromkeys(COLUMNS, ''))).items():
                        if not (names - conditional) <= live[column]:
                            return False
                return True

            try:
                wait_for(endpoints_known, timeout=DISCOVERY_TIMEOUT_S, spin=graph.spin,
                         what='the documented topics and services in the ROS graph')
            except TimeoutError:
                pass  # the comparison below names what is missing
            endpoints = {name: graph.endpoints(name) for name in NODES}
            yield declared, endpoints, set_results
    finally:
        graph.close()


def test_every_node_has_a_row():
    rows = readme_table()
    missing = [n for n in NODES if n not in rows]
    assert not missing, f'README.md node table has no row for {missing}'


@pytest.mark.parametrize('node', NODES)
def test_parameters_and_defaults_match(running, node):
    declared = running[0][node]
    row = readme_table().get(node)
    assert row is not None, f'README.md node table has no row for {node}'
    documented = _entries(row['parameters'])
    problems = []
    covered = set()
    for name, paren in documented:
        wildcard = WILDCARD.match(name)
        if wildcard:
            family = {d for d in declared if d.startswith(wildcard['prefix'])}
            if not family:
                problems.append(f'`{name}`: {node} declares no {wildcard["prefix"]}* parameter')
            covered |= family
            continue
        if name not in declared:
            problems.append(f'`{name}` is in README but {node} does not declare it')
            continue
        covered.add(name)
        value = declared[name]
        if paren is None:
            problems.append(f'`{name}`: README gives no default (declared {value!r})')
        elif value is not None and not same_default(value, parse_default(paren)):
            problems.append(f'`{name}`: README default ({paren}) but {node} declares '
                            f'{value!r}')
    for name in sorted(set(declared) - covered):
        problems.append(f'`{name}` ({declared[name]!r}) is declared by {node} but not in '
                        'README')
    assert not problems, f'README.md row of {node}:\n  ' + '\n  '.join(problems)


@pytest.mark.parametrize('node', NODES)
def test_topics_and_services_match(running, node):
    live = running[1][node]
    row = readme_table().get(node)
    assert row is not None, f'README.md node table has no row for {node}'
    problems = []
    for column, (names, conditional) in documented_endpoints(row).items():
        for name in sorted(live[column] - names):
            problems.append(f'{column}: {name} is used by {node} but not in README')
        for name in sorted(names - conditional - live[column]):
            problems.append(f'{column}: {name} is in README but {node} does not have it')
    assert not problems, f'README.md row of {node}:\n  ' + '\n  '.join(problems)


@pytest.mark.parametrize('node', NODES)
def test_parameters_are_read_only_at_run_time(running, node):
    """The nodes read their parameters once: a runtime set is refused, not silently ignored."""
    results = running[2][node]
    assert results, f'{node}: no parameter was tried'
    accepted = sorted(n for n, (ok, _) in results.items() if ok)
    assert not accepted, f'{node} accepted a runtime set of {accepted}'
    reasons = {reason for _, reason in results.values()}
    assert all('read-only' in r for r in reasons), reasons
