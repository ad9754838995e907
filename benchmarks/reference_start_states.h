// cpod's measurement hook for the reference C++ DESPOT (AdaCompNUS/despot), not part of it:
// `python -m benchmarks.reference patch DIR` copies this file to DIR/include and calls it from the start of
// BaseRockSample::CreateStartState and BaseTag::CreateStartState (Tag and LaserTag).
//
// With CPOD_START_STATES=FILE (a `python -m benchmarks.despot --write-start-states` file), game i starts from
// the file's i-th state line (lines starting with '#' are comments). The planner calls CreateStartState once
// before round 0 as well: that call gets game 0 too. Without the variable nothing changes.
#pragma once
#include <cstdlib>
#include <fstream>
#include <iostream>
#include <sstream>
#include <string>
#include <vector>

inline bool CpodNextStart(std::vector<int>& fields) {
	static std::vector<std::vector<int> > games;
	static bool loaded = false;
	static size_t calls = 0;
	const char* path = std::getenv("CPOD_START_STATES");
	if (path == NULL)
		return false;
	if (!loaded) {
		std::ifstream in(path);
		if (!in) {
			std::cerr << "CPOD_START_STATES: cannot read " << path << std::endl;
			std::exit(2);
		}
		std::string line;
		while (std::getline(in, line)) {
			if (line.empty() || line[0] == '#')
				continue;
			std::istringstream iss(line);
			std::vector<int> row;
			int value;
			while (iss >> value)
				row.push_back(value);
			games.push_back(row);
		}
		loaded = true;
	}
	size_t game = calls == 0 ? 0 : calls - 1;
	calls++;
	if (game >= games.size()) {
		std::cerr << "CPOD_START_STATES: " << path << " has no game " << game << std::endl;
		std::exit(2);
	}
	fields = games[game];
	std::cerr << "CPOD_START_STATES: game " << game << std::endl;
	return true;
}
