// Karras 2012 radix-tree construction and Apetrei 2014's bottom-up parent choice.
#pragma once
#include <cstdint>

#include "src/core/math.hpp"

namespace grove {

GROVE_HD int clz32(uint32_t x) {
#if GROVE_ON_DEVICE
    return __clz(static_cast<int>(x));
#else
    return x == 0 ? 32 : __builtin_clz(x);
#endif
}
GROVE_HD int clz64(uint64_t x) {
#if GROVE_ON_DEVICE
    return __clzll(static_cast<long long>(x));
#else
    return x == 0 ? 64 : __builtin_clzll(x);
#endif
}
GROVE_HD int key_clz(uint32_t x) { return clz32(x); }
GROVE_HD int key_clz(uint64_t x) { return clz64(x); }
template <class Key>
constexpr int key_width = static_cast<int>(sizeof(Key) * 8);

// Common-prefix length of keys i and j; equal keys are told apart by their index, so the
// tree stays a binary radix tree over (key, index). -1 when j is outside [0, n).
template <class Key>
GROVE_HD int karras_delta(const Key* keys, int n, int i, int j) {
    if (j < 0 || j >= n) return -1;
    const Key a = keys[i];
    const Key b = keys[j];
    if (a == b) return key_width<Key> + clz32(static_cast<uint32_t>(i ^ j));
    return key_clz(static_cast<Key>(a ^ b));
}

struct KarrasNode {
    int first, last;  // covered leaf range (sorted order), inclusive
    int split;        // left child covers [first, split], right child [split + 1, last]
};

// Internal node i of n - 1 (n >= 2), Karras 2012, Fig. 4.
template <class Key>
GROVE_HD KarrasNode karras_node(const Key* keys, int n, int i) {
    const int d = (karras_delta(keys, n, i, i + 1) - karras_delta(keys, n, i, i - 1)) >= 0 ? 1 : -1;
    const int delta_min = karras_delta(keys, n, i, i - d);
    int l_max = 2;
    while (karras_delta(keys, n, i, i + l_max * d) > delta_min) l_max *= 2;
    int l = 0;
    for (int t = l_max / 2; t >= 1; t /= 2)
        if (karras_delta(keys, n, i, i + (l + t) * d) > delta_min) l += t;
    const int j = i + l * d;
    const int delta_node = karras_delta(keys, n, i, j);
    int s = 0;
    int step = l;
    do {
        step = (step + 1) >> 1;
        const int cand = s + step;
        if (cand < l && karras_delta(keys, n, i, i + cand * d) > delta_node) s = cand;
    } while (step > 1);
    const int split = i + s * d + (d < 0 ? -1 : 0);
    return {i < j ? i : j, i < j ? j : i, split};
}

// Child references inside the radix tree: internal node index >= 0, leaf (sorted index) as ~i.
GROVE_HD int32_t karras_left_child(const KarrasNode& k) { return k.split == k.first ? ~k.split : k.split; }
GROVE_HD int32_t karras_right_child(const KarrasNode& k) {
    return k.split + 1 == k.last ? ~(k.split + 1) : k.split + 1;
}

// Apetrei 2014: a node covering [first, last] has as parent the neighbouring split (first - 1
// or last) whose keys share the longer prefix. Returns the parent's split index, and whether
// this node is its parent's right child. Needs n >= 2 and [first, last] != [0, n - 1].
struct ApetreiParent {
    int split;
    bool is_right_child;
};
template <class Key>
GROVE_HD ApetreiParent apetrei_parent(const Key* keys, int n, int first, int last) {
    if (first == 0) return {last, false};
    if (last == n - 1) return {first - 1, true};
    const int left = karras_delta(keys, n, first - 1, first);
    const int right = karras_delta(keys, n, last, last + 1);
    if (right > left) return {last, false};
    return {first - 1, true};
}

// Split axis of an inner node, from its children's boxes: the axis along which their centres
// are furthest apart, and which child is on the low side (see BvhNode::axis_info).
GROVE_HD int32_t split_axis_info(Aabb b0, Aabb b1) {
    const Vec3 c0 = b0.lo + b0.hi;
    const Vec3 c1 = b1.lo + b1.hi;
    const Vec3 d = {fabsf(c1.x - c0.x), fabsf(c1.y - c0.y), fabsf(c1.z - c0.z)};
    const int axis = largest_axis(d);
    const bool swap = get(c1, axis) < get(c0, axis);
    return axis | (swap ? 4 : 0);
}

}  // namespace grove
