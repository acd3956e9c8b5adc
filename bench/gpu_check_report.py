#!/usr/bin/python3
"""The one JSON and the short summary of bench/gpu_check.sh, from its work folder.

    gpu_check_report.py --work DIR --mode gpu|local --selector NAME --wall S --budget S
                        --checkpoint FILE --json OUT.json --summary OUT.txt

Reads what each step left in DIR (steps.tsv, logs/STEP.log, the gtest, vkdps-bench,
compare_torch.py and `vkdps eval` JSON files) and writes every figure, the device strings and
each step's status. Needs only the standard library: it must report even when nothing else ran.
Exits 0 when the JSON was written, whatever the steps did.
"""

import argparse
import json
import os
import re
import time


def read(path, limit=None):
    try:
        with open(path, errors='replace') as f:
            text = f.read()
    except OSError:
        return None
    return text if limit is None or len(text) <= limit else text[:limit] + '\n[... cut at %d characters]' % limit


def load_json(path):
    try:
        with open(path) as f:
            return json.load(f)
    except (OSError, ValueError):
        return None


def steps_of(work):
    rows = []
    for line in (read(os.path.join(work, 'steps.tsv')) or '').splitlines():
        name, status, rc, seconds, limit, note = (line.split('\t') + [''] * 6)[:6]
        rows.append({'name': name, 'status': status, 'rc': int(rc) if rc else None,
                     'seconds': float(seconds or 0), 'timeout_s': int(limit or 0), 'note': note,
                     'log': 'logs/%s.log' % name})
    return rows


def log_tail(work, name, lines=6):
    text = read(os.path.join(work, 'logs', name + '.log')) or ''
    return text.strip().splitlines()[-lines:]


def gtest_result(path):
    doc = load_json(path)
    if doc is None:
        return None
    failed = [s['name'] + '.' + t['name'] for s in doc.get('testsuites', []) for t in s.get('testsuite', [])
              if t.get('failures')]
    return {'tests': doc.get('tests'), 'failures': doc.get('failures'), 'disabled': doc.get('disabled'),
            'errors': doc.get('errors'), 'seconds': float(str(doc.get('time', '0')).rstrip('s') or 0),
            'failed': failed}


def device_lines(text):
    """The rows of `vkdps devices` (index, type, memory, name, driver)."""
    rows = []
    for line in (text or '').splitlines():
        m = re.match(r'^(\d+)\s+(\S+)\s+(\S+ \S+|\S+)\s+(.*?)\s{2,}(.*)$', line)
        if m:
            rows.append({'index': int(m.group(1)), 'type': m.group(2), 'memory': m.group(3),
                         'name': m.group(4).strip(), 'driver': m.group(5).strip()})
    return rows


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument('--work', required=True)
    ap.add_argument('--mode', required=True)
    ap.add_argument('--selector', required=True)
    ap.add_argument('--wall', type=float, required=True)
    ap.add_argument('--budget', type=float, required=True)
    ap.add_argument('--checkpoint', required=True)
    ap.add_argument('--json', required=True)
    ap.add_argument('--summary', required=True)
    a = ap.parse_args()
    w = a.work
    steps = steps_of(w)
    by_name = {s['name']: s for s in steps}
    report = {
        'schema': 'vkdps-gpu-check/1',
        'mode': a.mode,
        'finished_utc': time.strftime('%Y-%m-%dT%H:%M:%SZ', time.gmtime()),
        'wall_s': a.wall,
        'budget_s': a.budget,
        'vulkan_device_selector': a.selector,
        'checkpoint': a.checkpoint,
        'bundle_manifest': read(os.path.join(w, 'payload', 'MANIFEST.txt')),
        'steps': steps,
        'passed': [s['name'] for s in steps if s['status'] == 'pass'],
        'failed': [s['name'] for s in steps if s['status'] in ('fail', 'timeout')],
        'skipped': [s['name'] for s in steps if s['status'] == 'skipped'],
    }
    devices_log = read(os.path.join(w, 'logs', 'devices_icd.log')) if 'devices_icd' in by_name else None
    devices_log = devices_log or read(os.path.join(w, 'logs', 'devices.log'))
    report['device'] = {
        'host': read(os.path.join(w, 'logs', 'host.log'), 20000),
        'vkdps_devices': devices_log,
        'vulkan_devices': device_lines(devices_log),
        'torch': read(os.path.join(w, 'logs', 'torch.log')),
    }
    for s in steps:
        if s['status'] in ('fail', 'timeout'):
            s['log_tail'] = log_tail(w, s['name'])

    results = {}
    tests = {}
    for name in ('test_ops', 'test_dpsnet', 'test_cost_filtering', 'test_conv_tuning'):
        if name in by_name:
            tests[name] = gtest_result(os.path.join(w, name + '.json'))
            log = read(os.path.join(w, 'logs', name + '.log')) or ''
            m = re.search(r'^\[device\] (.*)$', log, re.M)
            if m and tests[name] is not None:
                tests[name]['device'] = m.group(1)
    results['tests'] = tests
    ops = load_json(os.path.join(w, 'bench_ops.json'))
    if ops is not None:
        results['bench_ops'] = {'device': ops.get('device'), 'driver': ops.get('driver'),
                                'repeats': ops.get('repeats'), 'ops': ops.get('ops')}
    e2e = {}
    for s in steps:
        if s['name'].startswith('e2e_'):
            doc = load_json(os.path.join(w, s['name'] + '.json'))
            e2e[s['name'][4:]] = doc
    results['end_to_end'] = e2e
    if 'tune' in by_name:
        results['tuning'] = read(os.path.join(w, 'logs', 'tune.log'), 20000)
    runs = {}
    for method in ('dpsnet', 'classic'):
        name = 'run_' + method
        if name in by_name:
            log = read(os.path.join(w, 'logs', name + '.log')) or ''
            m = re.search(r'against lavapipe: median relative error (\S+), max (\S+), pixels valid in both (\S+), '
                          r'same validity (\S+)', log)
            runs[method] = {'metrics_vs_ground_truth': load_json(os.path.join(w, name + '.eval.json')),
                            'vs_lavapipe': {'depth_median_rel_error': float(m.group(1)),
                                            'depth_max_rel_error': float(m.group(2)),
                                            'valid_in_both': float(m.group(3)),
                                            'same_validity': float(m.group(4))} if m else None}
    results['sample_runs'] = runs
    report['results'] = results

    summary = summarise(report)
    report['summary'] = summary
    with open(a.json, 'w') as f:
        json.dump(report, f, indent=1)
    with open(a.summary, 'w') as f:
        f.write(summary + '\n')
    return 0


def summarise(r):
    lines = ['vkdps GPU check (%s mode), %s, %.0f s of a %.0f s budget: %d steps passed, %d failed%s, %d skipped'
             % (r['mode'], r['finished_utc'], r['wall_s'], r['budget_s'], len(r['passed']), len(r['failed']),
                (' (%s)' % ', '.join(r['failed'])) if r['failed'] else '', len(r['skipped']))]
    devs = r['device']['vulkan_devices']
    if devs:
        lines.append('vulkan: ' + '; '.join('%s (%s, %s)' % (d['name'], d['type'], d['driver']) for d in devs))
    torch_log = (r['device']['torch'] or '').strip().splitlines()
    if torch_log:
        lines.append('pytorch: ' + ' | '.join(torch_log))
    for s in r['steps']:
        lines.append('  %-22s %-8s %6.1f s%s' % (s['name'], s['status'], s['seconds'],
                                                '  ' + s['note'] if s['note'] else ''))
    res = r['results']
    for name, t in res['tests'].items():
        if t:
            lines.append('%s: %s tests, %s failed, %.1f s%s' % (name, t['tests'], t['failures'], t['seconds'],
                                                               (': ' + ', '.join(t['failed'][:5])) if t['failed'] else ''))
    by_name = {s['name']: s for s in r['steps']}
    for config, doc in res['end_to_end'].items():
        step = by_name['e2e_' + config]
        if step['status'] == 'skipped':
            continue
        if not doc:
            lines.append('%s: no results (%s%s)' % (config, step['status'], ': ' + step['log_tail'][-1][:160]
                                                    if step.get('log_tail') else ''))
            continue
        for row in doc.get('configs', []):
            b = row['vkdps_bench']
            lines.append('%s: vkdps on %s: %.3f s median (cold %.2f s, peak %.0f MiB), depth vs CPU reference '
                         'median %.2g' % (config, row['vkdps_device'], row['vkdps_median_s'], row['vkdps_cold_s'],
                                          b.get('peak_device_mib', 0), b.get('depth_median_rel_error_vs_cpu', 0)))
            for p in row['peers']:
                lines.append('  %-52s %8.3f s  vkdps/peer %6.2fx  depth vs vkdps median %.2g'
                             % (p['label'], p['median_s'], p['ratio'], p['depth_median_rel_error']))
        if doc.get('error'):
            lines.append('  error: ' + doc['error'])
    for method, run in res['sample_runs'].items():
        if by_name['run_' + method]['status'] == 'skipped':
            continue
        m, v = run['metrics_vs_ground_truth'], run['vs_lavapipe']
        text = '`vkdps run` %s on samples/mvs_test_00000:' % method
        if m:
            text += ' abs_rel %.3f, a1 %.3f;' % (m.get('abs_rel', float('nan')), m.get('a1', float('nan')))
        if v:
            text += ' vs lavapipe median %.2g, same validity %.4f' % (v['depth_median_rel_error'], v['same_validity'])
        if by_name['run_' + method]['status'] != 'pass':
            text += ' ' + by_name['run_' + method]['status']
        lines.append(text)
    ops = res.get('bench_ops')
    if ops and ops.get('ops'):
        lines.append('op cases on %s (median ms, GFLOP/s):' % ops['device'])
        for o in ops['ops']:
            lines.append('  %-32s %9.3f %9.1f' % (o['op'], o['median_ms'], o['gflops']))
    return '\n'.join(lines)


if __name__ == '__main__':
    raise SystemExit(main())
