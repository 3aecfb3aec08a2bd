#!/usr/bin/env python3
"""Unpacks a .deb's data archive into a folder (for machines without dpkg)."""
import io, sys, tarfile

def members(path):
    data = open(path, 'rb').read()
    assert data[:8] == b'!<arch>\n', f'{path}: not a .deb'
    off = 8
    while off < len(data):
        name = data[off:off + 16].decode().strip().rstrip('/')
        size = int(data[off + 48:off + 58].decode().strip())
        yield name, data[off + 60:off + 60 + size]
        off += 60 + size + (size & 1)

deb, dest = sys.argv[1], sys.argv[2]
for name, blob in members(deb):
    if name.startswith('data.tar'):
        tarfile.open(fileobj=io.BytesIO(blob)).extractall(dest)
