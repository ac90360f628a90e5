"""The navigation half: environment, episodes, reference agents, topological graph, prompt, policies."""
