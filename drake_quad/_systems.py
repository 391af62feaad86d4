"""What keeps this package's Python systems collectable (pydrake 1.51, CPython 3.11).

Two pydrake behaviours made every closed loop immortal: the Diagram, its systems, their
OSQP workspaces and logs were never freed (≈ 4.7 MB per flight of 2 s; 50 flights in one
process took RSS from 158 to 391 MB):

1. A Python subclass of ``LeafSystem`` or ``Diagram`` gets from CPython a ``__dict__``
   slot of its own on top of the one pybind11's ``dynamic_attr`` gives the base, and the
   garbage collector then visits that one dict twice. Its reference count looks too high,
   so every cycle through it looks reachable, and pydrake's ``ref_cycle`` bookkeeping joins
   each system with its builder and its diagram in such cycles. ``__slots__ = ()`` in the
   subclass prevents the second slot (the instance keeps its one ``__dict__``): every system
   class of this package declares it, and a subclass of one of them must too.
2. ``DeclareVectorOutputPort`` keeps its calc callback in C++, a strong reference the
   collector cannot see; a callback that refers to its system (a bound method, a lambda on
   ``self``) is then a cycle that can never be freed. :func:`weak_calc` wraps a bound method
   so that the callback refers to its system weakly (the system owns the port, so the
   callback never outlives it).

tests/test_output_folder.py flies 20 flights in one process and bounds the growth of RSS.
"""

from __future__ import annotations

import weakref

__all__ = ["weak_calc"]


def weak_calc(method):
    """A calc callback for ``DeclareVectorOutputPort`` that calls the bound ``method`` of a
    system without keeping the system alive (see the module docstring)."""
    ref = weakref.WeakMethod(method)

    def calc(context, output):
        return ref()(context, output)

    return calc
