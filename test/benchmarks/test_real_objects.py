"""The real-object benchmark's objects, a quick pass: every claimed grasp is checked independently (the
soups' against their watertight originals)."""

import pytest

from formclosure_ros.benchmarks import real_objects


@pytest.fixture(scope='module')
def results():
    return real_objects.run(quick=True)


def test_no_false_claim_and_a_grasp_wherever_sampling_finds_one(results):
    summary = results['summary']
    assert summary['false_claims'] == 0, [r for r in results['cases'] if r['problems']]
    assert summary['cases'] == 14 * 6 and summary['sampling_finds_one'] >= 78
    missed = [r for r in results['cases'] if r['sampling_found'] and not r['verified']]
    assert summary['coverage'] >= 0.95, missed


def test_the_objects_are_what_a_stack_sends(results):
    by_name = {o['object']: o for o in results['objects']}
    assert 'union of 11 closed bodies' in by_name['torus, CoACD, 11 pieces (OBJ)']['surface']
    assert 'union of 3 closed bodies' in by_name['bracket, CoACD, 3 pieces, mm (STL soup)']['surface']
    assert '12 duplicate' in by_name['box saved twice, m']['surface']
    assert 'open' in by_name['open cylinder (no top), m']['surface']
    assert by_name['sphere, m, 5k triangles']['faces'] == 5120
    soups = [name for name in by_name if name.startswith('soup: ')]
    assert len(soups) == 5 and all(name in real_objects.ORIGINALS for name in soups)
    assert 'by their winding number' in by_name['soup: can of a tube and two caps']['surface']
