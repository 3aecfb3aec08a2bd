#include <gtest/gtest.h>

#include <algorithm>
#include <vector>

#include "src/core/karras.hpp"
#include "src/core/morton.hpp"

using namespace grove;

TEST(Morton, ExpandBits) {
    EXPECT_EQ(expand_bits_10(0x3ff), 0x09249249u);
    EXPECT_EQ(expand_bits_10(1), 1u);
    EXPECT_EQ(expand_bits_10(2), 8u);
    EXPECT_EQ(expand_bits_21((1u << 21) - 1), 0x1249249249249249ull);
}

TEST(Morton, CornersAndClamping) {
    const Aabb cb{{-1, -2, -3}, {1, 2, 3}};
    const MortonFrame f = make_morton_frame(cb, 10);
    EXPECT_EQ(morton30({-1, -2, -3}, f), 0u);
    EXPECT_EQ(morton30({1, 2, 3}, f), (1u << 30) - 1);  // the top corner clamps into the last cell
    EXPECT_EQ(morton30({5, 5, 5}, f), (1u << 30) - 1);  // outside: clamped
    EXPECT_EQ(morton30({-5, -5, -5}, f), 0u);
    const MortonFrame g = make_morton_frame(cb, 21);
    EXPECT_EQ(morton63({1, 2, 3}, g), (1ull << 63) - 1);
    // x is the most significant axis.
    EXPECT_EQ(morton30({1, -2, -3}, f), 0x09249249u << 2);
    EXPECT_EQ(morton30({-1, -2, 3}, f), 0x09249249u);
}

TEST(Morton, NanAndDegenerateBounds) {
    const Aabb cb{{0, 0, 0}, {1, 1, 1}};
    const MortonFrame f = make_morton_frame(cb, 10);
    EXPECT_EQ(morton30({NAN, NAN, NAN}, f), 0u);
    // All centroids equal: every axis is flat, every code is 0.
    const MortonFrame flat = make_morton_frame(Aabb{{2, 2, 2}, {2, 2, 2}}, 10);
    EXPECT_EQ(flat.scale.x, 0.0f);
    EXPECT_EQ(morton30({2, 2, 2}, flat), 0u);
    // One flat axis only.
    const MortonFrame f2 = make_morton_frame(Aabb{{0, 5, 0}, {1, 5, 1}}, 10);
    EXPECT_EQ(morton30({1, 5, 1}, f2), (expand_bits_10(1023) << 2) | expand_bits_10(1023));
    // Non-finite bounds give a usable frame.
    const MortonFrame f3 = make_morton_frame(Aabb{{-INFINITY, 0, 0}, {INFINITY, 1, 1}}, 10);
    EXPECT_EQ(f3.scale.x, 0.0f);
}

namespace {

struct RadixCheck {
    std::vector<int> leaf_seen;
    std::vector<int> node_seen;
};

// Walks the radix tree from the root and checks ranges: every leaf once, children tile the range.
void check_radix_tree(const std::vector<uint32_t>& keys) {
    const int n = static_cast<int>(keys.size());
    std::vector<int> leaf_seen(n, 0), node_seen(n - 1, 0);
    std::vector<std::pair<int, std::pair<int, int>>> stack{{0, {0, n - 1}}};
    while (!stack.empty()) {
        auto [i, range] = stack.back();
        stack.pop_back();
        ASSERT_GE(i, 0);
        ASSERT_LT(i, n - 1);
        ASSERT_EQ(node_seen[i]++, 0);
        const KarrasNode k = karras_node(keys.data(), n, i);
        ASSERT_EQ(k.first, range.first);
        ASSERT_EQ(k.last, range.second);
        ASSERT_GE(k.split, k.first);
        ASSERT_LT(k.split, k.last);
        const int32_t l = karras_left_child(k), r = karras_right_child(k);
        if (l < 0) leaf_seen[~l]++; else stack.push_back({l, {k.first, k.split}});
        if (r < 0) leaf_seen[~r]++; else stack.push_back({r, {k.split + 1, k.last}});
    }
    for (int c : leaf_seen) ASSERT_EQ(c, 1);
    for (int c : node_seen) ASSERT_EQ(c, 1);
}

}  // namespace

TEST(Karras, PaperExample) {
    // Karras 2012, Fig. 3: the 5-bit keys 00001 00010 00100 00101 10011 11000 11001 11110.
    const std::vector<uint32_t> keys = {0b00001, 0b00010, 0b00100, 0b00101, 0b10011, 0b11000, 0b11001, 0b11110};
    const int n = 8;
    struct Expect { int first, last, split; int32_t left, right; };
    const Expect expect[7] = {
        {0, 7, 3, 3, 4},        // root: children are internal nodes 3 and 4
        {0, 1, 0, ~0, ~1},      // node 1: leaves 0 and 1
        {2, 3, 2, ~2, ~3},      // node 2: leaves 2 and 3
        {0, 3, 1, 1, 2},        // node 3
        {4, 7, 4, ~4, 5},       // node 4: leaf 4 and node 5
        {5, 7, 6, 6, ~7},       // node 5: node 6 and leaf 7
        {5, 6, 5, ~5, ~6},      // node 6
    };
    for (int i = 0; i < n - 1; ++i) {
        const KarrasNode k = karras_node(keys.data(), n, i);
        EXPECT_EQ(k.first, expect[i].first) << "node " << i;
        EXPECT_EQ(k.last, expect[i].last) << "node " << i;
        EXPECT_EQ(k.split, expect[i].split) << "node " << i;
        EXPECT_EQ(karras_left_child(k), expect[i].left) << "node " << i;
        EXPECT_EQ(karras_right_child(k), expect[i].right) << "node " << i;
    }
    check_radix_tree(keys);
}

TEST(Karras, DuplicateKeys) {
    check_radix_tree({3, 3, 3, 3, 3, 3, 3});                 // all identical
    check_radix_tree({1, 1, 2, 2, 2, 7, 7, 9, 9, 9, 9});     // runs of duplicates
    check_radix_tree({5, 5});
    check_radix_tree({0, 1});
    check_radix_tree({0, 0, 0});
}

TEST(Karras, RandomSortedKeys) {
    uint32_t s = 12345;
    for (int trial = 0; trial < 20; ++trial) {
        const int n = 2 + trial * 37;
        std::vector<uint32_t> keys(n);
        for (auto& k : keys) {
            s = s * 1664525u + 1013904223u;
            k = (s >> 8) & (trial % 2 ? 0xffu : 0x3fffffffu);  // small range: many duplicates
        }
        std::sort(keys.begin(), keys.end());
        check_radix_tree(keys);
    }
}

TEST(Karras, ApetreiParentMatchesKarras) {
    // For every internal node, Apetrei's choice names the same parent split as Karras's tree.
    const std::vector<uint32_t> keys = {1, 1, 2, 4, 4, 4, 9, 12, 12, 30, 31, 31};
    const int n = static_cast<int>(keys.size());
    for (int i = 0; i < n - 1; ++i) {
        const KarrasNode k = karras_node(keys.data(), n, i);
        for (int side = 0; side < 2; ++side) {
            const int first = side == 0 ? k.first : k.split + 1;
            const int last = side == 0 ? k.split : k.last;
            const ApetreiParent p = apetrei_parent(keys.data(), n, first, last);
            EXPECT_EQ(p.split, k.split) << "node " << i << " side " << side;
            EXPECT_EQ(p.is_right_child, side == 1);
        }
    }
}
