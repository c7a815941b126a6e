"""Graph algorithms of the runner: strongly connected components, stepping order, feedthrough.

Plain functions on names and edges (no FMU): the Gauss-Seidel order of the
components, the loops among them, and how many propagation passes the initial
exchange needs (with the algebraic loops, which those passes cannot resolve).
"""
from collections import defaultdict
from heapq import heappop, heappush


def strongly_connected_components(nodes, successors):
    """Strongly connected components (Tarjan's algorithm, iterative).

    Parameters
    ----------
    nodes : sequence of hashable
        Every node.
    successors : mapping
        ``successors[node]`` is an iterable of nodes (missing key: none).

    Returns
    -------
    list of list
        The components in reverse topological order (a component comes after
        every component it has an edge to); each component's nodes in the order
        of *nodes*.

    Examples
    --------
    >>> strongly_connected_components("abcd", {"a": "b", "b": "ac", "c": "d"})
    [['d'], ['c'], ['a', 'b']]
    """
    rank = {n: i for i, n in enumerate(nodes)}
    index, low, on_stack = {}, {}, set()
    stack, result = [], []
    counter = 0
    for root in nodes:
        if root in index:
            continue
        work = [(root, iter(successors.get(root, ())))]
        index[root] = low[root] = counter
        counter += 1
        stack.append(root)
        on_stack.add(root)
        while work:
            node, it = work[-1]
            advanced = False
            for succ in it:
                if succ not in index:
                    index[succ] = low[succ] = counter
                    counter += 1
                    stack.append(succ)
                    on_stack.add(succ)
                    work.append((succ, iter(successors.get(succ, ()))))
                    advanced = True
                    break
                if succ in on_stack:
                    low[node] = min(low[node], index[succ])
            if advanced:
                continue
            work.pop()
            if work:
                parent = work[-1][0]
                low[parent] = min(low[parent], low[node])
            if low[node] == index[node]:
                comp = []
                while True:
                    n = stack.pop()
                    on_stack.discard(n)
                    comp.append(n)
                    if n == node:
                        break
                result.append(sorted(comp, key=rank.__getitem__))
    return result


def stepping_order(names, edges):
    """Gauss-Seidel order of components and the loops among them.

    Parameters
    ----------
    names : sequence of str
        Components in SSD order.
    edges : iterable of (str, str)
        ``(a, b)``: an output of ``a`` is connected to an input of ``b``.

    Returns
    -------
    order : list of str
        The condensation of the connection graph in topological order, ties
        broken by SSD order; SSD order inside a strongly connected component.
    loops : list of list of str
        Every strongly connected component of more than one component, and
        every component connected to itself, in SSD order.

    Examples
    --------
    >>> stepping_order(["p", "c", "l"], [("l", "c"), ("c", "p"), ("p", "c")])
    (['l', 'p', 'c'], [['p', 'c']])
    """
    succ = defaultdict(list)
    self_loops = set()
    for a, b in edges:
        if a == b:
            self_loops.add(a)
        elif b not in succ[a]:
            succ[a].append(b)
    sccs = strongly_connected_components(list(names), succ)
    rank = {n: i for i, n in enumerate(names)}
    scc_of = {n: i for i, comp in enumerate(sccs) for n in comp}
    indeg = [0] * len(sccs)
    out = defaultdict(set)
    for a, bs in succ.items():
        for b in bs:
            i, j = scc_of[a], scc_of[b]
            if i != j and j not in out[i]:
                out[i].add(j)
                indeg[j] += 1
    heap = [(rank[comp[0]], i) for i, comp in enumerate(sccs) if indeg[i] == 0]
    order = []
    while heap:
        _, i = heappop(heap)
        order.extend(sccs[i])
        for j in out[i]:
            indeg[j] -= 1
            if indeg[j] == 0:
                heappush(heap, (rank[sccs[j][0]], j))
    loops = [comp for comp in sccs if len(comp) > 1 or comp[0] in self_loops]
    loops.sort(key=lambda comp: rank[comp[0]])
    return order, loops


def feedthrough_passes(src_of, feedthrough, n_components):
    """Propagation passes needed at initialization, and the algebraic loops.

    Variable graph: connection edges output -> input and direct-feedthrough
    edges input -> output inside a component.  ``passes`` is one plus the
    longest chain of feedthrough edges; a strongly connected component of
    more than one variable is an algebraic loop.

    Parameters
    ----------
    src_of : mapping
        ``{(component, input): (component, output)}``: every connection.
    feedthrough : mapping
        ``{component: {output: set of inputs it depends on directly}}``, every
        output of every component.
    n_components : int
        Passes used when there is an algebraic loop (at least 2).

    Returns
    -------
    passes : int
    algebraic : list of (list of str, list of str)
        Per algebraic loop: its components and its variables ``"comp.var"``.

    Examples
    --------
    >>> feedthrough_passes({("b", "u"): ("a", "y")}, {"a": {"y": set()}, "b": {"z": {"u"}}}, 2)
    (2, [])
    """
    succ = defaultdict(list)
    nodes = []
    for (dc, dv), (sc, sv) in src_of.items():
        succ[(sc, sv)].append((dc, dv))
        nodes += [(sc, sv), (dc, dv)]
    for name, outputs in feedthrough.items():
        for out, ins in outputs.items():
            for i in ins:
                if (name, i) in src_of:
                    succ[(name, i)].append((name, out))
                    nodes.append((name, out))
    nodes = list(dict.fromkeys(nodes))
    sccs = strongly_connected_components(nodes, succ)
    algebraic = []
    for comp in sccs:
        if len(comp) > 1:
            comps = list(dict.fromkeys(c for c, _ in comp))
            algebraic.append((comps, [f"{c}.{v}" for c, v in comp]))
    if algebraic:
        return max(2, n_components), algebraic
    level = {}
    for comp in reversed(sccs):           # sources first
        (c, v), = comp
        if v in feedthrough[c]:           # an output
            level[(c, v)] = 1 + max((level.get(src_of[(c, i)], 0)
                                     for i in feedthrough[c][v] if (c, i) in src_of),
                                    default=-1)
    return 1 + max(level.values(), default=0), []
