"""moirl_ros.nodes.parameters.typed_value: a parameter's value read as its default's type."""

import pytest

from moirl_ros.core.errors import InvalidOptionsError
from moirl_ros.nodes.parameters import typed_value


@pytest.mark.parametrize('default, value, expected', [
    (100.0, 100, 100.0), (100.0, 2.5, 2.5), (20, 7, 7), (True, False, False),
    ('kuka', 'pm1', 'pm1'), (None, [0.1, 2], [0.1, 2]), ([0.0], [1, 2], [1, 2]),
])
def test_values_of_the_default_type_are_taken(default, value, expected):
    got = typed_value('p', default, value)
    assert got == expected and type(got) is type(expected)


@pytest.mark.parametrize('default, value, words', [
    (100.0, True, 'must be a number, got True'), (100.0, 'fast', 'must be a number'),
    (20, 2.5, 'must be an integer, got 2.5'), (20, False, 'must be an integer'),
    (True, 1, 'must be true or false, got 1'), ('kuka', 3, 'must be a string, got 3'),
])
def test_other_types_are_refused_naming_the_parameter(default, value, words):
    with pytest.raises(InvalidOptionsError, match=f'parameter p {words}'):
        typed_value('p', default, value)
