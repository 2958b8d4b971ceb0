"""Constitutive models shipped with tsph, each registered under the
``tsph.models`` entry-point group exactly as a third-party package would."""
