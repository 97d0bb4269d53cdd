"""The SeqNet authors' model and sequence code, re-implemented from their definition for the parity
tests (oravus/seqNet @ 6b83d36: ``seqNet.py`` class ``seqNet``; ``get_models.py`` ``pool =
Sequential(seqNet, Flatten, L2Norm)``; ``datasets.py`` ``getSeqInds``; ``test.py``
``aggregateMatchScores``). Not vprbench code."""
import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F


class seqNet(nn.Module):
    def __init__(self, inDims, outDims, seqL, w=5):
        super(seqNet, self).__init__()
        self.inDims = inDims
        self.outDims = outDims
        self.w = w
        self.conv = nn.Conv1d(inDims, outDims, kernel_size=self.w)

    def forward(self, x):
        if len(x.shape) < 3:
            x = x.unsqueeze(1)  # convert [B,C] to [B,1,C]
        x = x.permute(0, 2, 1)  # from [B,T,C] to [B,C,T]
        seqFt = self.conv(x)
        seqFt = torch.mean(seqFt, -1)
        return seqFt


class Flatten(nn.Module):
    def forward(self, input):
        return input.view(input.size(0), -1)


class L2Norm(nn.Module):
    def __init__(self, dim=1):
        super().__init__()
        self.dim = dim

    def forward(self, input):
        return F.normalize(input, p=2, dim=self.dim)


def authors_pool(inDims, outDims, seqL, w):
    return nn.Sequential(*[seqNet(inDims, outDims, seqL, w), Flatten(), L2Norm()])


def getSeqInds(idx, seqL, maxNum, minNum=0, retLenDiff=False):
    seqLOrig = seqL
    seqInds = np.arange(max(minNum, idx - seqL // 2), min(idx + seqL - seqL // 2, maxNum), 1)
    lenDiff = seqLOrig - len(seqInds)
    if retLenDiff:
        return lenDiff
    if seqInds[0] == minNum:
        seqInds = np.concatenate([seqInds, np.arange(seqInds[-1] + 1, seqInds[-1] + 1 + lenDiff, 1)])
    elif lenDiff > 0 and seqInds[-1] in range(maxNum - 1, maxNum):
        seqInds = np.concatenate([np.arange(seqInds[0] - lenDiff, seqInds[0], 1), seqInds])
    return seqInds


def aggregateMatchScores(dbDesc, qDesc, refCandidates):
    """``(K, numQ)`` sequence scores: dbDesc ``(numDb, seqL, D)``, qDesc ``(numQ, seqL, D)``."""
    numQ = qDesc.shape[0]
    dMat_seq = -1 * torch.ones(refCandidates.transpose().shape)
    for j in range(numQ):
        for i, r in enumerate(refCandidates[j]):
            dMat = torch.cdist(dbDesc[r].unsqueeze(0), qDesc[j].unsqueeze(0))
            dMat_seq[i, j] = torch.diagonal(dMat, 0, 1, 2).mean(-1)
    return dMat_seq.detach().cpu().numpy()
