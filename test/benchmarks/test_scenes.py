"""The scene benchmark on two of its objects: every grasp passes the independent fingertip check."""

from formclosure_ros.benchmarks import scenes


def test_resting_objects_get_admissible_grasps_only():
    names = ('box saved twice, m', 'soup: can of a tube and two caps', 'dome on a creased base, m')
    results = scenes.run(quick=True, only=names)
    summary = results['summary']
    assert summary['cases'] == 3 * 4 and summary['refused_objects'] == 0
    assert summary['false_claims'] == 0 and summary['grasps'] > 12
    missed = [r for r in results['cases'] if r['sampling_found'] and not r['verified']]
    assert summary['coverage'] == 1.0, missed
    assert 'false claims: 0 of' in scenes.text_report(results)
