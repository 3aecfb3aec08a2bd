// `grove bench --study FILE`: a benchmark study written down once (TOML or JSON), run part by
// part through bench::run and merged into one results file, so a report is one command away.
#pragma once
#include <map>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <vector>

#include "tools/bench.hpp"

namespace grove::study {

struct Part {
    std::string name;
    std::string description;
    bench::Options options;
    std::map<std::string, std::string> where;  // key -> "FILE: parts[i].key (line N)", for later checks
};

struct Study {
    std::string name;
    std::string description;
    std::string file;
    std::vector<Part> parts;
};

// Command-line settings that replace those of every part (a smaller smoke run of a study).
struct Overrides {
    std::optional<std::string> device;
    std::optional<int> warmup, repeat, max_views, width, height, samples;
    // Slices (empty: all): keep only these of each selected part's builders, kernels, ray types
    // and modes, so that a part too long for one device call runs as several. Each value must be
    // one the part has (any kernel where the part says "all").
    std::vector<std::string> builders, kernels, ray_types, modes;
};

// Reads a study from .toml or .json. Unknown keys and bad values throw grove::Error naming the
// key (and the line, for TOML).
Study load(const std::string& path);

// The validator behind load(): `doc` is the study as JSON; `lines` maps key paths to TOML lines.
Study parse(const nlohmann::json& doc, const std::string& file, const std::map<std::string, int>* lines = nullptr);

// Applies overrides and keeps only the named parts (all when `only` is empty).
void select(Study& s, const Overrides& o, const std::vector<std::string>& only);

// A part's resolved options, as recorded in meta.study.parts and printed by --dry-run.
nlohmann::ordered_json describe(const Part& p);

// `<study name>-results.json`.
std::string default_results_path(const Study& s);

// Runs every part and merges the results: one meta (with meta.study), the build and trace
// records of all parts, each tagged with its part. The file is rewritten after every part, so
// a long run that stops early keeps what it measured (meta.study.complete says which).
nlohmann::ordered_json run(const Study& s, const std::string& json_path);

}  // namespace grove::study
