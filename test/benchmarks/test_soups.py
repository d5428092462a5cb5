"""The soup benchmark's small soups, in metres and in millimetres: loaded, true, and no false claim."""

import numpy as np
import pytest

from formclosure_ros.benchmarks import soups


def test_every_small_soup_loads_true_to_its_original_and_the_same_in_millimetres():
    rows = soups.measure_soups()
    assert len(rows) == 2 * len(soups.SOUPS)
    assert [r['soup'] for r in rows if r['error']] == []
    false = [(r['soup'], r['units'], r['problems']) for r in rows if r['false_claims']]
    assert sum(r['false_claims'] for r in rows) == 0, false
    assert all(r['claimed'] > 0 for r in rows), [(r['soup'], r['units'], r['status']) for r in rows]
    assert max(r['com_error'] for r in rows) <= soups.COM_TOLERANCE
    for metres, millimetres in zip(rows[::2], rows[1::2]):
        assert metres['soup'] == millimetres['soup'] and metres['units'] == 'm'
        assert millimetres['faces'] == metres['faces'] and millimetres['solid'] == metres['solid']
        assert millimetres['center_of_mass_source'] == metres['center_of_mass_source']
        assert np.allclose(millimetres['center_of_mass'], metres['center_of_mass'], atol=1e-9)
        assert millimetres['characteristic_length'] == pytest.approx(metres['characteristic_length'],
                                                                     rel=1e-9)
