#!/usr/bin/env python3
"""Block products per shell of LAF's elimination under other node orders (issue 15, item 4).

Standard library only. For a random sample of centres of an assembly it builds the shell of order m on the
unfolded periodic contact graph (rattlers removed, as `Network::from_assembly` does), orders the inner
nodes with the centre last, and counts the 6 x 6 block products of the block Cholesky with the forward
substitution (per column with r rows below the diagonal: r scalings, r(r + 1)/2 updates, r + 1
right-hand-side products), the count the shell solve does. Orders:

- md: exact minimum degree with the centre held back (the Rust order up to tie-breaking);
- md-rand*: the same on a random renumbering of the nodes (the spread due to ties alone);
- nd<leaf>/<levels>: nested dissection by geometric bisection (planes through the centre at the top,
  through the median below; of the three axes the smallest vertex separator, each the better of one cut
  side or a greedy vertex cover of the cut edges), <levels> levels, parts of <= <leaf> nodes not cut,
  minimum degree inside every part and separator (constrained minimum degree);
- sphere[d]: minimum degree with the nodes at graph distance d from the centre held back to the end
  (a separator shaped as a sphere around the centre, which is all the solve needs);
- and, for md, the products by fundamental-supernode width (the width the elimination's kernels see).

Usage: python3 reports/bench/shell_orders.py ASSEMBLY_DIR M SAMPLES
"""
import collections
import csv
import heapq
import json
import random
import sys


def read(d):
    cell = json.load(open(d + "/meta.json"))["cell"]
    L = [cell[i][i] for i in range(3)]
    pos = [(float(r["x"]), float(r["y"]), float(r["z"])) for r in csv.DictReader(open(d + "/particles.csv"))]
    con = [(int(r["p"]), int(r["q"]), (int(r["sx"]), int(r["sy"]), int(r["sz"])))
           for r in csv.DictReader(open(d + "/contacts.csv"))]
    alive = [True] * len(con)
    while True:
        deg = [0] * len(pos)
        for k, (p, q, _) in enumerate(con):
            if alive[k]:
                deg[p] += 1
                deg[q] += 1
        changed = False
        for k, (p, q, _) in enumerate(con):
            if alive[k] and (deg[p] < 3 or deg[q] < 3):
                alive[k] = False
                changed = True
        if not changed:
            break
    adj = collections.defaultdict(list)
    for k, (p, q, s) in enumerate(con):
        if alive[k]:
            adj[p].append((q, s, 1))
            adj[q].append((p, s, -1))
    return L, pos, adj


def shell(L, pos, adj, c, m):
    nodes = [(c, (0, 0, 0))]
    index = {nodes[0]: 0}
    depth = [0]
    edges = set()
    h = 0
    while h < len(nodes):
        a, im = nodes[h]
        d, i = depth[h], h
        h += 1
        if d == m:
            continue
        for b, s, sign in adj[a]:
            nxt = (b, tuple(im[t] + sign * s[t] for t in range(3)))
            if nxt not in index:
                index[nxt] = len(nodes)
                nodes.append(nxt)
                depth.append(d + 1)
            j = index[nxt]
            if depth[j] < m and i != j:
                edges.add((min(i, j), max(i, j)))
    inner = sum(1 for x in depth if x < m)
    g = [set() for _ in range(inner)]
    for i, j in edges:
        g[i].add(j)
        g[j].add(i)
    xyz = [tuple(pos[p][t] + im[t] * L[t] for t in range(3)) for p, im in nodes[:inner]]
    return g, xyz, depth[:inner]


def min_degree(g, level):
    """Exact minimum degree, lowest level first (the centre has the highest)."""
    e = [set(s) for s in g]
    done = [False] * len(g)
    order = []
    heap = [(level[v], len(e[v]), -v, v) for v in range(len(g))]
    heapq.heapify(heap)
    while heap:
        _, d, _, v = heapq.heappop(heap)
        if done[v] or d != len(e[v]):
            continue
        done[v] = True
        order.append(v)
        for u in e[v]:
            e[u] |= e[v]
            e[u].discard(u)
            e[u].discard(v)
            heapq.heappush(heap, (level[u], len(e[u]), -u, u))
    return order


def structure(g, order):
    position = [0] * len(g)
    for k, v in enumerate(order):
        position[v] = k
    e = [set(position[u] for u in g[v]) for v in order]
    rows = []
    for k in range(len(g)):
        r = sorted(x for x in e[k] if x > k)
        rows.append(r)
        if r:
            e[r[0]] |= set(r)
            e[r[0]].discard(r[0])
    return rows


def products(rows):
    return sum(len(r) + len(r) * (len(r) + 1) // 2 + len(r) + 1 for r in rows)


def separator(g, nodes, xyz, centre):
    best = None
    for a in range(3):
        if centre is not None:
            cut = xyz[centre][a]
        else:
            cut = sorted(xyz[v][a] for v in nodes)[len(nodes) // 2]
        left = {v for v in nodes if xyz[v][a] < cut}
        right = set(nodes) - left
        lb = {v for v in left if any(u in right for u in g[v])}
        rb = {v for v in right if any(u in left for u in g[v])}
        sep = lb if len(lb) < len(rb) else rb
        uncovered = {(v, u) for v in left for u in g[v] if u in right}
        cover = set()
        while uncovered:
            count = collections.Counter()
            for v, u in uncovered:
                count[v] += 1
                count[u] += 1
            w = count.most_common(1)[0][0]
            cover.add(w)
            uncovered = {(v, u) for v, u in uncovered if w not in (v, u)}
        if len(cover) < len(sep):
            sep = cover
        if centre is not None:
            sep = sep | {centre}
        if best is None or len(sep) < len(best):
            best = sep
    return best


def dissection_levels(g, xyz, leaf, levels):
    level = [0] * len(g)

    def parts(nodes):
        inside, seen, out = set(nodes), set(), []
        for v in nodes:
            if v in seen:
                continue
            stack, part = [v], []
            seen.add(v)
            while stack:
                x = stack.pop()
                part.append(x)
                for u in g[x]:
                    if u in inside and u not in seen:
                        seen.add(u)
                        stack.append(u)
            out.append(part)
        return out

    def cut(nodes, lev, centre):
        if len(nodes) <= leaf or lev <= 0:
            return
        sep = separator(g, nodes, xyz, centre)
        for v in sep:
            level[v] = lev
        for part in parts([v for v in nodes if v not in sep]):
            cut(part, lev - 1, None)

    cut(list(range(len(g))), levels, 0)
    level[0] = levels + 1
    return level


def supernode_widths(rows, hist):
    n, f = len(rows), 0
    while f < n:
        last = f
        while last + 1 < n and rows[last] == [last + 1] + rows[last + 1]:
            last += 1
        w, r = last - f + 1, len(rows[last])
        for i in range(f, last + 1):
            hist[w] += (i - f) * (2 + len(rows[i]))
        hist[w] += w * (r * (r + 1) // 2 + r)
        f = last + 1


def main():
    d, m, samples = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
    L, pos, adj = read(d)
    random.seed(1)
    centres = random.sample(sorted(p for p in adj if adj[p]), samples)
    total, widths, inner = collections.Counter(), collections.Counter(), 0
    for c in centres:
        g, xyz, depth = shell(L, pos, adj, c, m)
        inner += len(g)
        held = [0] * len(g)
        held[0] = 1
        rows = structure(g, min_degree(g, held))
        total["md"] += products(rows)
        supernode_widths(rows, widths)
        for t in range(3):
            perm = list(range(1, len(g)))
            random.shuffle(perm)
            perm = [0] + perm
            inv = [0] * len(g)
            for a, b in enumerate(perm):
                inv[b] = a
            gp = [set(inv[u] for u in g[perm[a]]) for a in range(len(g))]
            total[f"md-rand{t}"] += products(structure(gp, min_degree(gp, held)))
        for leaf, levels in [(32, 1), (32, 2)]:
            lv = dissection_levels(g, xyz, leaf, levels)
            total[f"nd{leaf}/{levels}"] += products(structure(g, min_degree(g, lv)))
        for k in [1, 2, 3]:
            lv = [1 if depth[v] == k else 0 for v in range(len(g))]
            lv[0] = 2
            total[f"sphere[{k}]"] += products(structure(g, min_degree(g, lv)))
    print(f"{d}, m = {m}, {samples} shells, {inner / samples:.1f} inner nodes per shell")
    print("order        block products per shell   / md")
    for k, v in total.items():
        print(f"{k:12s} {v / samples:12.0f} {v / total['md']:12.3f}")
    print("md's products by supernode width (gather + scatter), cumulative share")
    acc, all_ = 0, sum(widths.values())
    for w in sorted(widths):
        acc += widths[w]
        print(f"width {w:3d}: {widths[w] / samples:9.0f}  {acc / all_:.3f}")


if __name__ == "__main__":
    main()
