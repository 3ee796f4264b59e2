# Paper-scale equal-Z table from the committed CSVs: reports/paper (the four pressures) and
# reports/paper-z5.52 (the packing at the paper's Z). Magnitudes |dev| in %, truth = exact, kt/kn = 0.8.
import csv
rows = list(csv.DictReader(open('reports/paper/deviations.csv'))) + list(csv.DictReader(open('reports/paper-z5.52/deviations.csv')))
def d(a, kt, m, basis, g):
    for r in rows:
        if r['assembly'] == a and r['kt_kn'] == kt and r['estimator'] == 'laf' and r['m'] == str(m) and r['basis'] == basis and r['truth'] == 'exact':
            return 100 * abs(float(r['dev_g' if g else 'dev_k'])), float(r['z'])
eq, lo, hi = 'yade-p4.7e-3-30000', 'yade-p3e-3-30000', 'yade-p7e-3-30000'
print('| number | paper | equal Z (5.532) | Δ | interpolated (5.318, 5.743) | Δ | nearest 7e-3 (5.743) | Δ |')
for label, p, m, b, g in [('K m3 stress', 1, 3, 'stress', 0), ('K m3 energy', 4, 3, 'energy', 0), ('G m3 stress', 4, 3, 'stress', 1), ('G m3 energy', 14, 3, 'energy', 1), ('G m1 stress', 29, 1, 'stress', 1), ('G m2 stress', 12, 2, 'stress', 1)]:
    (e, _), (l, zl), (h, zh) = d(eq, '0.8', m, b, g), d(lo, '0.8', m, b, g), d(hi, '0.8', m, b, g)
    i = l + (h - l) * (5.52 - zl) / (zh - zl)
    print(f'| {label} | {p} | {e:.2f} | {e-p:+.2f} | {i:.2f} | {i-p:+.2f} | {h:.2f} | {h-p:+.2f} |')
for label, (p0, p1), g in [('K m3 over kt/kn (Fig. 5)', (1, 2), 0), ('G m3 over kt/kn (Fig. 5)', (3, 6), 1)]:
    kts = ['0.2', '0.4', '0.6', '0.8', '1']
    e = [d(eq, k, 3, 'stress', g)[0] for k in kts]
    ii = []
    for k in kts:
        (l, zl), (h, zh) = d(lo, k, 3, 'stress', g), d(hi, k, 3, 'stress', g)
        ii.append(l + (h - l) * (5.52 - zl) / (zh - zl))
    n = [d(hi, k, 3, 'stress', g)[0] for k in kts]
    f = lambda v: f'{min(v):.2f}–{max(v):.2f}'
    dd = lambda v: max([min(v) - p0, max(v) - p1], key=abs)
    print(f'| {label} | {p0}–{p1} | {f(e)} | {dd(e):+.2f} | {f(ii)} | {dd(ii):+.2f} | {f(n)} | {dd(n):+.2f} |')
for label, (p0, p1), g in [('K m3 over Z (Fig. 4)', (1, 6), 0), ('G m3 over Z (Fig. 4)', (2, 16), 1)]:
    v = [d(a, '0.8', 3, 'stress', g)[0] for a in ['yade-p0.9e-3-30000', 'yade-p3e-3-30000', eq, 'yade-p7e-3-30000', 'yade-p14e-3-30000']]
    print(f'| {label} | {p0}–{p1} | {min(v):.2f}–{max(v):.2f} | {max([min(v)-p0, max(v)-p1], key=abs):+.2f} | | | | |')
